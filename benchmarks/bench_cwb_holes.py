"""The CWB solve with plan bins missing (issue 15): gold-paint with 0 %, 1 % and 5 % holes.

Corpus: the shared MERL set (Neural-BRDF fits) at 90×90×180 without the paper's four test
materials; its CWB at 3 % (Haar, linear) and the corpus prior, as ``brdflab analyze`` makes
them. The truth (a test material, gold-paint by default) gets holes (NaN, a MERL file's −1) at
a seeded random fraction of the plan's bins, is sampled at the plan as ``brdflab evaluate``
does, reconstructed with ``cwb`` and scored in the three metrics of ``core.metrics``: against
the truth with its holes (what ``evaluate`` reports) and against the whole truth (the holes'
own bins too).

Run: ``.venv/bin/python benchmarks/bench_cwb_holes.py [--work DIR] [--material NAME] [--zip Z]``
(the first run builds the corpus, ~1 min, and the analysis and plan, ~5 min on 2 cores, cached
in DIR, default /tmp/brdflab-cwb-holes; then ~10 s per solve). ``--grid 16x16x32`` runs the
same on a coarse grid in seconds. Prints a markdown table; writes nothing into the repository.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from core import metrics, plans
from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.grid import Grid
from core.materials import corpus as corpora
from core.materials import nbrdf
from core.reconstruction import cwb_solve
from core.reconstruction.cwb import analyze, residual_mean
from core.reconstruction.reconstruct import reconstruct, sample

ZIP = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "merl_nbrdf.zip"


def holes(truth: TabulatedBrdf, plan: plans.Plan, fraction: float, seed: int) -> TabulatedBrdf:
    """``truth`` with NaN (all channels) at ``fraction`` of the plan's bins, drawn by ``seed``."""
    bins = np.unique(plan.bins)
    k = round(fraction * bins.size)
    gone = np.random.default_rng(seed).choice(bins, k, replace=False)
    values = truth.values.reshape(3, -1).copy()
    values[:, gone] = np.nan
    return TabulatedBrdf(values.reshape(truth.values.shape), name=truth.name)


def cwb_plan(work: Path, grid: Grid, zip_path: Path) -> plans.Plan:
    """The corpus (the MERL set less the paper's four) and its 3 % CWB plan, cached in ``work``."""
    cdir = work / "corpus"
    if not (cdir / "corpus.json").is_file():
        t = time.perf_counter()
        corpora.build(f"nbrdf:{zip_path}", cdir, exclude=corpora.PAPER_TEST_MATERIALS, grid=grid)
        print(f"corpus built in {time.perf_counter() - t:.0f} s")
    c = corpora.load(cdir)
    path = work / "cwb.npz"
    if not path.is_file():
        t = time.perf_counter()

        def materials():
            return ((n, c.values[i]) for i, n in enumerate(c.names))

        a = analyze(materials(), c.grid, precision=0.03)
        prior = residual_mean(materials(), a)
        cwb_solve.build_plan(a, name="cwb", prior=prior).save(path)
        print(f"analysis, prior and plan in {time.perf_counter() - t:.0f} s")
    return plans.load(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, help="cache folder (default /tmp/brdflab-cwb-holes)")
    ap.add_argument("--zip", type=Path, default=ZIP, help=f"Neural-BRDF zip (default {ZIP})")
    ap.add_argument("--material", default="gold-paint", help="a test material of the zip")
    ap.add_argument("--grid", default="90x90x180", help="n_th x n_td x n_pd")
    ap.add_argument("--fractions", default="0,0.01,0.05", help="fractions of plan bins missing")
    ap.add_argument("--seeds", type=int, default=1, help="hole draws per fraction")
    args = ap.parse_args()
    grid = Grid(*(int(v) for v in args.grid.split("x")))
    work = args.work or Path("/tmp/brdflab-cwb-holes") / args.grid
    work.mkdir(parents=True, exist_ok=True)
    plan = cwb_plan(work, grid, args.zip)
    truth = nbrdf.decode(next(nbrdf.iter_networks(args.zip, [args.material])), grid)
    print(
        f"\n## {args.material}, CWB plan {np.unique(plan.bins).size:,} bins, "
        f"{plan.meta['cwb_size']:,} coefficients, grid {args.grid}\n"
    )
    print(
        "| plan bins missing | seed | relative RMS % | cos-weighted RMS % | log RMSE "
        "| whole truth: relative / cos-weighted % / log | solve s |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for fraction in (float(f) for f in args.fractions.split(",")):
        for seed in range(args.seeds if fraction > 0 else 1):
            holed = holes(truth, plan, fraction, seed)
            t = time.perf_counter()
            try:
                est = reconstruct("cwb", sample(holed, plan), plan=plan)
            except ConfigError as err:
                print(f"| {100 * fraction:g} % | {seed} | refused: {err} | | | | |")
                continue
            s = time.perf_counter() - t
            m, w = metrics.compare(est, holed), metrics.compare(est, truth)
            gone = est.meta.get("missing_bins", 0)
            print(
                f"| {100 * fraction:g} % ({gone:,}) | {seed} | {100 * m['relative_rms']:.3f} "
                f"| {100 * m['cosine_weighted_rms']:.3f} | {m['log_rmse']:.5f} "
                f"| {100 * w['relative_rms']:.3f} / {100 * w['cosine_weighted_rms']:.3f} / "
                f"{w['log_rmse']:.5f} | {s:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
