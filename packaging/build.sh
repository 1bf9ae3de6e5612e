#!/usr/bin/env bash
# Build the brdflab desktop bundle with PyInstaller: packaging/dist/brdflab/brdflab.
#
#   packaging/build.sh                 use the project's venv (.venv; `make setup` if missing)
#   BRDFLAB_VENV=/tmp/v packaging/build.sh   a separate venv, created and filled if missing
#
# Then packaging/check.sh runs the bundle offscreen.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/.." && pwd)"
VENV="${BRDFLAB_VENV:-$ROOT/.venv}"
PYTHON="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
    echo "== creating $VENV"
    "$PYTHON" -m venv "$VENV"
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
fi
if ! "$VENV/bin/python" -c "import importlib.metadata as m; m.version('brdflab')" 2>/dev/null; then
    echo "== installing brdflab into $VENV"
    "$VENV/bin/python" -m pip install --quiet "$ROOT"
fi
if ! "$VENV/bin/python" -m PyInstaller --version >/dev/null 2>&1; then
    echo "== installing PyInstaller into $VENV"
    "$VENV/bin/python" -m pip install --quiet "pyinstaller>=6.6"
fi
echo "== PyInstaller $("$VENV/bin/python" -m PyInstaller --version), $("$VENV/bin/python" -V)"

# The desktop icon: rendered from the SVG when it is missing or older than the SVG.
SVG="$ROOT/resources/icons/brdflab.svg"
PNG="$HERE/brdflab.png"
if [ ! -f "$PNG" ] || [ "$SVG" -nt "$PNG" ]; then
    QT_QPA_PLATFORM=offscreen "$VENV/bin/python" "$HERE/render_icon.py" "$PNG" 256
fi

start=$(date +%s)
cd "$HERE"
"$VENV/bin/python" -m PyInstaller --noconfirm --clean --log-level WARN \
    --distpath "$HERE/dist" --workpath "$HERE/build" "$HERE/brdflab.spec"

# Desktop integration files next to the bundle, ready to install (see README.md).
cp "$HERE/brdflab.desktop" "$PNG" "$HERE/dist/"
end=$(date +%s)

echo "== built $HERE/dist/brdflab in $((end - start)) s; size $(du -sh "$HERE/dist/brdflab" | cut -f1)"
