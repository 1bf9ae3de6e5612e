"""``brdflab calibrate``: calibrate a rig (sphere, arm zero and tilt, white reference) into a file.

The work is :func:`app.scan_runner.open_calibration` (shared with the GUI's Calibrate page);
this module drives the generator, writes the calibration (``--out``) and prints its
residuals. ``brdflab scan --calibration CAL.json`` then reuses it without re-measuring.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from core.acquisition.calibration.files import write_calibration
from core.acquisition.calibration.procedure import charuco_intrinsics, residual_lines
from core.errors import ConfigError
from core.progress import Progress
from devices.cameras.charuco import CharucoSpec
from devices.config import load_rig

from ..scan_runner import open_calibration
from .cmd_scan import add_instant_argument, add_rig_argument, instant_clock, say_stopped


def register(sub):
    p = sub.add_parser(
        "calibrate",
        help="calibrate a rig's sphere, arm and radiometric scale into a file",
        description="Photograph the sphere from both sides (outline: centre and distance), "
        "the specular highlight at several arm angles (arm zero and tilt) and the white "
        "reference (radiometric scale); write the calibration as JSON and print residuals.",
    )
    add_rig_argument(p)
    p.add_argument("--out", required=True, metavar="CAL.json", help="calibration file to write")
    p.add_argument(
        "--work",
        metavar="DIR",
        help="keep the raw brackets and HDR images here (default: a temporary folder)",
    )
    p.add_argument(
        "--material",
        metavar="F",
        help="simulated camera's sample (a glossy one gives the sharpest highlight)",
    )
    source = p.add_mutually_exclusive_group()
    source.add_argument(
        "--intrinsics",
        metavar="CAL.json",
        help="take the intrinsics from this calibration (file or session folder)",
    )
    source.add_argument(
        "--charuco",
        metavar="DIR",
        help="fit the intrinsics to the ChArUco board views (raw .dng files) in DIR first",
    )
    p.add_argument(
        "--board",
        default="7x5:4:3:DICT_5X5_100",
        metavar="NXxNY:SQUARE:MARKER:DICT",
        help="the ChArUco board: squares, square and marker side in mm, ArUco dictionary "
        "(default 7x5:4:3:DICT_5X5_100)",
    )
    add_instant_argument(p)
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    target = Path(args.out)
    if target.is_dir():
        raise ConfigError(f"{target}: is a folder; --out names the calibration file to write")
    if not target.parent.is_dir():
        raise ConfigError(f"{target.parent}: no such folder for --out")
    clock = instant_clock(args)
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="brdflab-calibrate-") as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        run_ = open_calibration(
            args.rig,
            work,
            material=args.material,
            intrinsics=_charuco(args, out) if args.charuco else args.intrinsics,
            clock=clock,
            log=lambda line: print(line, file=out.err),
        )
        with run_:
            try:
                for ev in run_:
                    if isinstance(ev, Progress):
                        out.progress(ev.done, ev.total, ev.message, started=started)
            except BaseException:  # an error or Ctrl-C while the axes move: stop, say so
                run_.close()
                print(file=out.err)  # off the progress line
                say_stopped(out, run_.stopped)
                raise
        cal = run_.calibration
    if cal is None:  # the generator always ends with the result; a guard, not a path
        raise ConfigError("the calibration did not finish")
    write_calibration(target, cal)
    lines = residual_lines(cal)
    for line in lines:
        out.say(line)
    out.say(f"wrote {target}; reuse it with: brdflab scan --calibration {target} ...")
    return {
        "out": str(target),
        "work": str(args.work) if args.work else None,
        "seconds": round(time.monotonic() - started, 2),
        "calibration": cal.to_dict(),
        "report": lines,
    }


def parse_board(text: str) -> CharucoSpec:
    """``--board`` ``NXxNY:SQUARE:MARKER[:DICT]`` as a :class:`CharucoSpec`."""
    parts = text.split(":")
    try:
        nx, ny = (int(v) for v in parts[0].lower().split("x"))
        spec = CharucoSpec(nx, ny, float(parts[1]), float(parts[2]), *parts[3:4])
        if len(parts) > 4 or min(nx, ny) < 2 or not 0 < spec.marker_mm < spec.square_mm:
            raise ValueError
        spec.board()
    except (ValueError, IndexError):
        raise ConfigError(
            f"--board {text!r}: expected NXxNY:SQUARE_MM:MARKER_MM[:DICT] with at least 2x2 "
            "squares, 0 < marker < square and an OpenCV ArUco dictionary name"
        ) from None
    return spec


def _charuco(args, out):
    """The intrinsics from ``--charuco DIR`` (a calibration carrying only them)."""
    spec = parse_board(args.board)
    folder = Path(args.charuco)
    if not folder.is_dir():
        raise ConfigError(f"{folder}: no such folder of ChArUco views (--charuco)")
    raws = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".dng")
    if not raws:
        raise ConfigError(f"{folder}: no .dng board views (--charuco)")
    config = load_rig(args.rig)
    out.say(f"fitting the intrinsics to {len(raws)} ChArUco views in {folder}…")
    return charuco_intrinsics(raws, spec.board(), config.geometry.bench().camera, rig=config.name)
