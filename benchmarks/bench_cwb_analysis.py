"""CWB analysis of the shared MERL set without the paper's four test materials, and the
"CWB representation" error of those four (Matusik et al. 2003, section 8, first row).

Run: ``.venv/bin/python benchmarks/bench_cwb_analysis.py [N_TRAIN]`` (~5 min on 2 cores for
all 96). Prints numbers; asserts nothing.
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import numpy as np

from core import metrics
from core.grid import MERL_GRID
from core.materials import nbrdf
from core.materials.corpus import PAPER_TEST_MATERIALS
from core.reconstruction.cwb import analyze, project

ZIP = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "merl_nbrdf.zip"
PAPER = {  # the paper's "CWB representation" row, %
    "dark-red-paint": 0.7,
    "gold-paint": 0.9,
    "specular-orange-phenolic": 2.1,
    "alum-bronze": 1.2,
}


def main() -> None:
    limit = int(sys.argv[1]) if len(sys.argv) > 1 else None
    names = [n for n in nbrdf.list_materials(ZIP) if n not in PAPER_TEST_MATERIALS][:limit]
    t0 = time.perf_counter()
    corpus = ((net.name, nbrdf.decode(net).values) for net in nbrdf.iter_networks(ZIP, names))
    cwb = analyze(
        corpus,
        MERL_GRID,
        progress=lambda done, name: print(f"\r{done}/{len(names)}", end="", flush=True),
    )
    elapsed = time.perf_counter() - t0
    print(
        f"\nCWB of {len(names)} materials (Haar, 3 %, linear): {cwb.indices.size:,} coefficients "
        f"in {elapsed:.0f} s, median {np.median(cwb.counts):.0f} per BRDF and channel"
    )
    print("  per level:", cwb.level_sizes())
    print(f"  {'material':28s} {'ours':>7s} {'paper':>7s}   cos-weighted  log-RMSE")
    for net in nbrdf.iter_networks(ZIP, PAPER_TEST_MATERIALS):
        truth = nbrdf.decode(net)
        m = metrics.compare(project(truth.values, cwb), truth)
        print(
            f"  {net.name:28s} {100 * m['relative_rms']:6.2f}% {PAPER[net.name]:6.1f}%"
            f"   {100 * m['cosine_weighted_rms']:9.2f}%  {m['log_rmse']:.5f}"
        )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory {peak:.0f} MiB")


if __name__ == "__main__":
    main()
