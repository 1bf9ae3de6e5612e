"""The table of docs/acceptance.md: measured vs ideal-sampling error per method, and the same
for deliberately broken calibrations.

Run from the repository root::

    .venv/bin/python benchmarks/acceptance_table.py [--out FOLDER] [--json]

It builds the corpus and plans of ``tests/app/acceptance_setup.py``, scans the simulated rig
(real DNG, rawpy, EXR, bins; ~50 arm angles) three times — as configured, with the true arm
zero 10° off the rig file's, and auto-bracketed — and prints one row per method and
variant (~2–3 min).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.acquisition.session import measured_table
from core.errors import BrdflabError
from tests.app import acceptance_setup as acc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="work folder (default: a temporary one)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.out or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        setup = acc.build(folder)
        t_setup = time.perf_counter() - started
        session = acc.scan(setup, folder / "session")
        t_scan = time.perf_counter() - started - t_setup
        measurements = {name: acc.variant(session, setup, name) for name in acc.VARIANTS}
        # Whole scans of a rig whose true arm zero differs from the rig file's (the sim
        # camera's true_arm_zero_offset_deg; the runner's calibration should find it), and
        # of an auto-bracketed scan.
        extra = {
            "rig arm zero +10 deg, calibrated (scan)": {
                "camera_settings": {"true_arm_zero_offset_deg": 10.0}
            },
            "auto exposures (scan)": {"exposures": "auto"},
        }
        for i, (name, kwargs) in enumerate(extra.items()):
            try:
                other = acc.scan(setup, folder / f"extra-{i}", **kwargs)
            except BrdflabError as err:
                print(f"{name}: skipped ({err})", file=sys.stderr)
                continue
            measurements[name] = measured_table(other)
        rows = []
        for name, measured in measurements.items():
            got = acc.measured_errors(setup, measured)
            for m in acc.METHODS:
                ideal = setup.ideal[m]
                rows.append(
                    {
                        "variant": name,
                        "method": m,
                        "plan_bins": int(setup.plans[m].bins.size),
                        "ideal": ideal,
                        "measured": got[m],
                        "ratio": got[m] / max(ideal, acc.FLOOR),
                        "factor": acc.FACTOR[m],
                        "passes": acc.passes(m, got[m], ideal),
                    }
                )
    info = {
        "grid": str(acc.GRID),
        "material": acc.MATERIAL,
        "corpus": acc.CORPUS,
        "reachable_bins": int(setup.reach.sum()),
        "valid_bins": int(acc.GRID.valid.sum()),
        "arm_angles": len(session.angles_deg),
        "setup_s": round(t_setup, 1),
        "scan_s": round(t_scan, 1),
    }
    if args.json:
        print(json.dumps({**info, "rows": rows}, indent=2, allow_nan=False, default=str))
        return 0
    print(", ".join(f"{k} {v}" for k, v in info.items()))
    print("| calibration | method | plan bins | ideal | measured | ratio | factor | passes |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        measured = "refused" if r["measured"] == float("inf") else f"{100 * r['measured']:.2f} %"
        ratio = "–" if r["measured"] == float("inf") else f"{r['ratio']:.2f}"
        print(
            f"| {r['variant']} | {r['method']} | {r['plan_bins']} | {100 * r['ideal']:.2f} % "
            f"| {measured} | {ratio} | {r['factor']:g} | {'yes' if r['passes'] else 'no'} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
