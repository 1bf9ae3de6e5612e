#!/usr/bin/env bash
# Run the built bundle (packaging/dist/brdflab) offscreen and check that it works frozen:
# --version, synth + info on a synthesized MERL file, the devices' built-in drivers, the
# whole GUI demo on the simulated rig (Modbus turntable, Zaber stage, DNG camera), which must
# exit 0 and leave a screenshot of every page and the exported BRDF in the session, and that
# session re-binned and reconstructed by pca from a freshly built corpus.
#
#   packaging/check.sh [BUNDLE_DIR]        (default packaging/dist/brdflab; build.sh first)
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
BUNDLE="${1:-$HERE/dist/brdflab}"
BIN="$BUNDLE/brdflab"
[ -x "$BIN" ] || { echo "check: $BIN not found (run packaging/build.sh first)" >&2; exit 1; }

export QT_QPA_PLATFORM=offscreen
WORK="$(mktemp -d "${TMPDIR:-/tmp}/brdflab-check.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
# Keep the check away from the user's settings, plans and sessions.
export HOME="$WORK/home" XDG_CONFIG_HOME="$WORK/home/.config" XDG_DATA_HOME="$WORK/home/.local/share"
mkdir -p "$HOME"
# Run from elsewhere, so that nothing can come from the source tree instead of the bundle.
cd "$WORK"

fail() { echo "check: FAIL: $*" >&2; exit 1; }
step() { echo "== $*"; }

step "brdflab --version"
version="$("$BIN" --version)" || fail "--version exited $?"
echo "$version"
[[ "$version" == *unknown* ]] && fail "--version says unknown: the brdflab metadata is not bundled"

step "brdflab synth + info"
"$BIN" synth ggx --param roughness=0.15 --param fresnel=gold --grid 16x16x32 --out "$WORK/ggx.binary" \
    || fail "synth exited $?"
"$BIN" info "$WORK/ggx.binary" || fail "info exited $?"
"$BIN" --json info "$WORK/ggx.binary" > "$WORK/info.json" || fail "info --json exited $?"
grep -q '"' "$WORK/info.json" || fail "info --json printed no JSON"

step "brdflab render (cv2 / PNG writing)"
"$BIN" render "$WORK/ggx.binary" --view sphere --out "$WORK/sphere.png" || fail "render exited $?"
[ -s "$WORK/sphere.png" ] || fail "render wrote no PNG"

step "device drivers frozen: Modbus TCP turntable and Zaber stage (serial socket://) on the sim rig"
"$BIN" device turntable status --rig sim || fail "device turntable status exited $?"
"$BIN" device stage status --rig sim || fail "device stage status exited $?"

step "brdflab gui --rig sim --demo (the whole simulated session, offscreen)"
shots="$WORK/shots" session="$WORK/session"
start=$(date +%s)
timeout 300 "$BIN" gui --rig sim --demo --screenshots "$shots" --session "$session" \
    || fail "gui --demo exited $?"
echo "(demo: $(( $(date +%s) - start )) s)"
for page in rig calibrate plan scan reconstruct export; do
    ls "$shots" | grep -qi "$page.*\.png$" || fail "no screenshot of the $page page in $shots"
done
n=$(find "$shots" -name '*.png' -size +1k | wc -l)
[ "$n" -ge 6 ] || fail "expected 6 screenshots, found $n"
find "$session" -name '*.binary' | grep -q . || fail "the demo exported no .binary into $session"
ls "$shots"

step "the demo's session re-binned, and reconstructed by pca from a corpus (frozen core.acquisition.rebin, core.materials.corpus)"
"$BIN" corpus build --source synthetic:6 --grid 16x16x32 --out "$WORK/corpus" || fail "corpus build exited $?"
"$BIN" rebin "$session" --calibration "$session" --out "$WORK/rebinned" || fail "rebin exited $?"
"$BIN" reconstruct "$WORK/rebinned" --method pca --corpus "$WORK/corpus" --out "$WORK/pca.binary" \
    || fail "reconstruct --method pca exited $?"
"$BIN" info "$WORK/pca.binary" > /dev/null || fail "the pca reconstruction does not read back"

echo "check: OK ($BUNDLE, $(du -sh "$BUNDLE" | cut -f1))"
