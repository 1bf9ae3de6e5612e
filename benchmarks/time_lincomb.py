"""Time a full-resolution linear-combination reconstruction (fit and whole-table combination).

Builds an 800-sample plan of the given model on the corpus, samples gold-paint from the shared
Neural-BRDF zip at it (``--rgb``: in R, G and B at every plan bin, as a scan measures), and
reconstructs it ``--repeat`` times. Prints best and median.

    .venv/bin/python benchmarks/time_lincomb.py --corpus /tmp/corpus96 [--model tables]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import plans
from core.materials import corpus as corpus_mod
from core.materials import nbrdf
from core.reconstruction import lincomb
from core.reconstruction.reconstruct import reconstruct, sample


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", default="/tmp/corpus96")
    ap.add_argument("--model", default="tables-squared", choices=lincomb.MODELS)
    ap.add_argument("--n", type=int, default=800)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument(
        "--rgb", action="store_true", help="R, G and B at every plan bin, as a scan measures"
    )
    args = ap.parse_args()
    corp = corpus_mod.load(args.corpus)
    net = nbrdf.load_network(corpus_mod.SHARED_NBRDF_ZIP, "gold-paint")
    truth = nbrdf.decode(net)
    t = time.perf_counter()
    plan = lincomb.build_plan(corp, args.n, model=args.model, rng=np.random.default_rng(1))
    print(f"plan ({args.model}, n={args.n}, first of the process): {time.perf_counter() - t:.1f} s")
    at = plans.Plan(plan.name, "scan", plan.grid, np.unique(plan.bins)) if args.rgb else plan
    measured = sample(truth, at)
    reconstruct("lincomb", measured, plan=plan, corpus=corp)  # compiles the kernel, if any
    times = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        reconstruct("lincomb", measured, plan=plan, corpus=corp)
        times.append(time.perf_counter() - t)
    print(
        f"reconstruct: best {min(times):.3f} s, median {np.median(times):.3f} s "
        f"of {args.repeat} (load average {os.getloadavg()[0]:.1f})"
    )


if __name__ == "__main__":
    main()
