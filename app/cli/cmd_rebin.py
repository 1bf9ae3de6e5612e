"""``brdflab rebin``: bin a session's stored HDR frames again with another calibration.

The original session is only read; the result is a new session folder
(:func:`core.acquisition.rebin.rebin`)
that ``brdflab reconstruct`` takes like any other.
"""

from __future__ import annotations

import shlex
import time
from pathlib import Path

import numpy as np

from core.acquisition.calibration.procedure import residual_lines
from core.acquisition.rebin import rebin


def register(sub):
    p = sub.add_parser(
        "rebin",
        help="re-bin a session's HDR frames with another calibration into a new session",
        description="Bin the merged HDR images of a session again with another rig "
        "calibration (a calibration.json or another session of the same rig), writing a new "
        "session folder; the original is left untouched.",
    )
    p.add_argument("session", metavar="SESSION", help="the session folder to re-bin")
    p.add_argument(
        "--calibration",
        required=True,
        metavar="CAL.json|SESSION",
        help="the calibration to bin with (brdflab calibrate --out, or a session folder)",
    )
    p.add_argument("--out", required=True, metavar="NEW_SESSION", help="new session folder")
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    started = time.monotonic()
    new = rebin(
        Path(args.session),
        Path(args.calibration),
        out=Path(args.out),
        progress=lambda done, total: out.progress(done, total, "re-binning", started=started),
    )
    cal = new.rig_calibration  # as stored: the given geometry, with its radiometry
    assert cal is not None
    for line in residual_lines(cal):
        out.say(f"calibration: {line}")
    with np.load(new.folder / "bins.npz", allow_pickle=False) as z:
        measured = int(z["bins"].size)
    angles = len(new.finished())
    seconds = round(time.monotonic() - started, 2)
    out.say(f"rebinned {angles} arm angles into {new.folder}: {measured:,} bins measured")
    out.say(
        f"  reconstruct: brdflab reconstruct {shlex.quote(str(new.folder))} --method pullpush "
        "--out F.binary"
    )
    return {
        "session": str(new.folder),
        "source": str(args.session),
        "state": new.state,
        "angles": angles,
        "measured_bins": measured,
        "seconds": seconds,
        "calibration": cal.to_dict(),
    }
