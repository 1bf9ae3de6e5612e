# ruff: noqa: E402  (BLAS is held to one thread before numpy is imported)
"""A scan in real time on a simulated rig: wall time per photo and in all, where it goes.

Run: ``.venv/bin/python benchmarks/bench_scan_realtime.py [--rig sim] [--photos 20]
[--calibration CAL.json]``. Connects the rig with its simulators on the real clock (the arm
moves at the rig's speed, as without ``--instant``), reuses the given rig calibration (without
one it calibrates first, on a fake clock, and prints how long that took), and scans ``--photos``
arm angles evenly spread over 10°–160° on the MERL grid (every bin each photo sees) into a
temporary session. Prints per photo the move, the capture (the simulated camera renders and
writes its DNGs) and the processing (decode, merge, EXR, binning, samples, journal), which runs
beside the move to the next angle (a move the scan made meanwhile shows as ~0 s), then the
total. The target (issue 14): 20 photos of ``--rig sim`` in ≤ 2 minutes. Asserts nothing.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads its BLAS

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from app.rig_link import RigLink
from core import plans
from core.acquisition.calibration.procedure import read_calibration
from core.acquisition.scan import Binned, Captured, Moved, ScanDevices, scan
from core.acquisition.session import Session
from core.grid import MERL_GRID


def _calibration(rig: str, given: str | None, folder: Path):
    if given:
        return read_calibration(given)
    from app.cli.main import main

    out = folder / "calibration.json"
    t = time.perf_counter()
    assert main(["calibrate", "--rig", rig, "--out", str(out), "--instant"]) == 0
    print(f"calibrated (instant) in {time.perf_counter() - t:.1f} s")
    return read_calibration(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", default="sim")
    parser.add_argument("--photos", type=int, default=20)
    parser.add_argument("--calibration", help="a rig calibration to reuse (calibration.json)")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cal = _calibration(args.rig, args.calibration, folder)
        started = time.perf_counter()
        link = RigLink(args.rig).connect()
        try:
            config = link.config
            devices = ScanDevices(turntable=link.axes["turntable"], camera=link.camera)
            angles = np.linspace(10.0, 160.0, args.photos).round(2).tolist()
            session = Session.create(
                folder / "session",
                bench=config.geometry.bench(),
                plan=plans.dense(MERL_GRID),
                angles_deg=angles,
                exposures_s=config.geometry.exposure_ladder_s,
                calibration=cal,
                rig=config.snapshot(),
            )
            setup = time.perf_counter() - started
            rows = []
            mark = time.perf_counter()
            times: dict[str, float] = {}
            for ev in scan(
                devices,
                session.bench,
                session.plan,
                session,
                calibration=session.calibration,
                exposures=session.exposures_s,
            ):
                now = time.perf_counter()
                if isinstance(ev, Moved):
                    times = {"move": now - mark}
                elif isinstance(ev, Captured):
                    times["capture"] = now - mark
                elif isinstance(ev, Binned):
                    times["process"] = now - mark
                    rows.append((ev.angle_deg, times, ev.samples))
                else:
                    continue
                mark = now
            total = time.perf_counter() - started
        finally:
            link.close()
        cam, frames = config.geometry.camera, len(config.geometry.exposure_ladder_s)
        print(
            f"rig {config.name}: {cam.width}×{cam.height}, {len(rows)} photos over "
            f"{angles[0]:g}°–{angles[-1]:g}°, {frames}-frame bracket"
        )
        for angle, t, n in rows:
            print(
                f"  arm {angle:6.1f}°  move {t['move']:5.2f} s  capture {t['capture']:5.2f} s  "
                f"process ‖ next move {t['process']:5.2f} s  ({n:,} samples)"
            )
        sums = {k: sum(t[k] for _, t, _ in rows) for k in ("move", "capture", "process")}
        print(
            f"in all {total:.1f} s: connect and session {setup:.1f} s, moves {sums['move']:.1f} s, "
            f"captures {sums['capture']:.1f} s, processing beside the next move "
            f"{sums['process']:.1f} s (target ≤ 120 s)"
        )


if __name__ == "__main__":
    main()
