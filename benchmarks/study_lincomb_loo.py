"""Leave-one-material-out over the whole corpus: the tables model with and without its trend.

Each corpus material is reconstructed from an n-sample plan with the other materials as the corpus:
their tables as atoms, the prior learned again without it (``core.reconstruction.tables_prior``),
the ridge by leave-one-out and, for ``trend``, the prior centred on the nearest of the others
(``core.reconstruction.tables_prior.nearest_material``). The held-out truth is itself a corpus
table, so its error over every valid bin comes from the Gram matrix alone: no table is formed. The
plan (its leverage draw) is made from the whole corpus, the held-out material included, which
flatters both variants alike. Prints the median and mean relative RMS over the materials and how
often the trend wins.

    .venv/bin/python benchmarks/study_lincomb_loo.py --corpus /tmp/corpus96 --n 100,800
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.materials import corpus as corpus_mod
from core.reconstruction import lincomb, tables_prior
from core.reconstruction.tables_prior import kernel_eig, nearest_material, ridge_scale, select_ridge

RHO = lincomb.CHANNEL_CORRELATION


def prior_without(gram: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The atoms other than material m's, and the prior factor learned from them alone."""
    keep = np.flatnonzero(np.arange(gram.shape[0]) // 3 != m)
    W = tables_prior.loo_coefficients(gram[np.ix_(keep, keep)])
    S = W.T @ W / W.shape[0]
    mix = tables_prior.PRIOR_MIX
    S = mix * S + (1.0 - mix) * np.trace(S) / S.shape[0] * np.eye(S.shape[0])
    ev, V = np.linalg.eigh(S)
    return keep, V * np.sqrt(np.maximum(ev, 0.0))


def held_out_errors(corp, gram, norms, priors, n: int, seed: int) -> dict[str, np.ndarray]:
    """Relative RMS (%) of every material from one n-row plan, per variant."""
    plan = lincomb.build_plan(corp, n, rng=np.random.default_rng(seed))
    rows = lincomb.plan_rows(plan)
    size = corp.grid.size
    o, bins = rows // size, rows % size
    A = lincomb.table_rows(corp, bins) * np.asarray(plan.data["weights"])[:, None]
    at = np.arange(rows.size)
    errs: dict[str, list[float]] = {"none": [], "trend": []}
    for m in range(len(corp)):
        keep, F = priors[m]
        X, b, nk = A[:, keep], A[at, 3 * m + o], norms[keep]
        white = (X / nk) @ F
        eig = kernel_eig(white, o, channel_correlation=RHO)
        ridge = select_ridge(white, b, o, channel_correlation=RHO, eig=eig)
        g, h = gram[np.ix_(keep, keep)], gram[keep][:, 3 * m : 3 * m + 3]
        tt = np.diag(gram)[3 * m : 3 * m + 3]
        for variant in errs:
            k, s, fit_b = -1, 0.0, b
            if variant == "trend":
                own = X[at[:, None], 3 * np.arange(len(corp) - 1) + o[:, None]]
                lam = ridge * ridge_scale(white)
                k, s = nearest_material(white, own, b, o, lam, channel_correlation=RHO, eig=eig)
                if k >= 0:
                    fit_b = b - s * own[:, k]
            W = lincomb.fit_tables(X, fit_b, o, nk, ridge=ridge, channel_correlation=RHO, prior=F)
            if k >= 0:
                W[np.arange(3), 3 * k + np.arange(3)] += s
            e = sum(W[c] @ g @ W[c] - 2 * W[c] @ h[:, c] + tt[c] for c in range(3))
            errs[variant].append(100 * np.sqrt(max(e, 0.0) / tt.sum()))
    return {k: np.array(v) for k, v in errs.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", default="/tmp/corpus96")
    ap.add_argument("--n", default="100,400,800", help="plan sizes (scalar samples)")
    ap.add_argument("--seeds", default="1,2,3")
    args = ap.parse_args(argv)
    corp = corpus_mod.load(args.corpus)
    t = time.perf_counter()
    gram, norms = tables_prior.table_gram(corp)
    priors = [prior_without(gram, m) for m in range(len(corp))]
    print(f"{len(corp)} materials; Gram and {len(corp)} priors in {time.perf_counter() - t:.0f} s")
    print("    n seed  median none  trend  mean none  trend  wins (relative RMS)")
    for n in (int(x) for x in args.n.split(",")):
        for seed in (int(x) for x in args.seeds.split(",")):
            e = held_out_errors(corp, gram, norms, priors, n, seed)
            a, b = e["none"], e["trend"]
            print(
                f"{n:5d} {seed:4d}  {np.median(a):10.2f}% {np.median(b):5.2f}%  "
                f"{a.mean():8.2f}% {b.mean():5.2f}%  {int(np.sum(b < a))}/{a.size}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
