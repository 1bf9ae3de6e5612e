"""Arm angles and estimated scan time on the simulated rig, with and without the planner's
minimum-gain stop (``plan_scan(min_gain=...)``); the table of docs/acceptance.md.

Run from the repository root::

    .venv/bin/python benchmarks/planner_min_gain.py [--cwb PLAN.npz] [--gains 1,10,50,200]
        [--samples 1,4] [--no-dense]

Plans: ``dense`` (every valid MERL bin), ``cwb`` (the file given with ``--cwb``, e.g. from
``brdflab analyze``; left out without it) and 800 random valid MERL bins (seed 0).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import plans
from core.acquisition.arm_angles import Timing, candidate_angles, coverage, greedy_cover
from core.grid import Grid
from devices.config import load_rig


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cwb", type=Path, help="a CWB plan on the MERL grid")
    p.add_argument("--gains", default="1,10,50,200", help="min_gain values")
    p.add_argument("--samples", default="1,4", help="min_samples values")
    p.add_argument("--no-dense", action="store_true", help="leave out the dense plan (slow)")
    args = p.parse_args(argv)
    rig = load_rig("sim")
    bench = rig.geometry.bench()
    grid = Grid()
    the_plans = {} if args.no_dense else {"dense": plans.dense(grid)}
    if args.cwb:
        the_plans["cwb"] = plans.load(args.cwb)
    valid = np.flatnonzero(grid.valid.ravel())
    pick = np.sort(np.random.default_rng(0).choice(valid, 800, replace=False))
    the_plans["800 random"] = plans.Plan("random-800", "lincomb", grid, pick)
    timing = Timing(exposures_s=tuple(rig.geometry.exposure_ladder_s))
    cands = candidate_angles(-170.0, 170.0, step_deg=0.5)
    print("| plan | min samples | min gain | angles | short bins | estimated | saved |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, plan in the_plans.items():
        started = time.perf_counter()
        counts, _ = coverage(bench, plan, cands)
        t_cov = time.perf_counter() - started
        total = np.asarray(counts.sum(axis=0)).ravel()
        for ms in (int(v) for v in args.samples.split(",")):
            need = np.minimum(total, ms)
            base = None
            for g in (int(v) for v in args.gains.split(",")):
                chosen = greedy_cover(counts, need, min_gain=g)
                angles = np.sort(cands[chosen])
                if angles.size and abs(angles[-1]) < abs(angles[0]):
                    angles = angles[::-1]  # the sweep starts at the end nearer 0° (plan_scan)
                got = np.asarray(counts[sorted(chosen)].sum(axis=0)).ravel()
                short = int(np.sum(got < need))
                moves = np.abs(np.diff(np.r_[0.0, angles]))
                est = float(np.sum(moves / timing.speed_deg_s) + angles.size * timing.per_angle_s())
                base = est if base is None else base
                print(
                    f"| {name} ({plan.bins.size:,} bins) | {ms} | {g} | {angles.size} | "
                    f"{short:,} | {est:,.0f} s | {base - est:,.0f} s |"
                )
        print(f"<!-- {name}: coverage of {cands.size} candidates in {t_cov:.1f} s -->")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
