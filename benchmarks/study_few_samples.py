"""Why 100 samples do not reach the linear combination's 800-sample error in relative RMS.

Two measurements on the paper's four held-out materials (relative RMS, median over them):

1. **Dimension.** The best fit over *every* valid bin (no sampling error at all) when each channel's
   coefficients are restricted to the k leading directions of the learned prior
   (``core.reconstruction.tables_prior.prior_factor``), with and without the best single scaled
   corpus material as a trend beside them. A fit from n scalar samples cannot determine more than n
   directions, so the k ≈ n rows bound any method in this family from n samples. Beside it, the best
   fit from only s corpus tables, the support chosen knowing the truth (orthogonal matching
   pursuit): the best a sparse-recovery method could find.
2. **What the error is made of.** An n-sample plan (``core.reconstruction.lincomb.build_plan``,
   defaults) is reconstructed, then corrected *knowing the truth* (oracles): one scale per (θh, θd)
   cell, per (θh, θd, 20° of φd), and a log-linear correction f·exp(c + v·x) in the network inputs x
   (Sztrajman et al.'s half/difference vectors, first and second order). How much of the error each
   family removes says how many numbers a method would have to learn.

    .venv/bin/python benchmarks/study_few_samples.py --corpus /tmp/corpus96 [--n 100] [--seed 1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from study_lincomb_pca import TESTS, gram_products

from core import metrics
from core.materials import corpus as corpus_mod
from core.materials import nbrdf
from core.reconstruction import lincomb, tables_prior
from core.reconstruction.reconstruct import reconstruct, sample

DIMENSIONS = (10, 20, 40, 60, 100, 150, 200, 288)
#: The grazing strip that holds 79–93 % of ‖f‖² (benchmarks/study_energy.py): θh < 4.4°, θd ≥ 72°.
STRIP = (slice(0, 20), slice(72, 90))


def subspace_bounds(G, h, tt, F, *, dims=DIMENSIONS, trend: bool) -> dict[int, list[float]]:
    """Relative RMS (%) per test material of the all-bins fit in the k leading prior directions.

    ``G`` (q, q), ``h[name]`` (3, q), ``tt[name]`` (3,) from :func:`gram_products`; ``F`` (q, q)
    the prior factor of the unit-norm tables. With ``trend`` the single corpus material (its
    three channel tables, one scale) that lowers the error most is added beside the k
    directions, as ``trend="material"`` does in a plan's fit.
    """
    norms = np.sqrt(np.diag(G))
    norms = np.where(norms > 0, norms, 1.0)
    Gu = G / np.outer(norms, norms)
    lead = np.argsort(np.sum(F**2, axis=0))[::-1]
    M = G.shape[0] // 3
    out: dict[int, list[float]] = {}
    for k in dims:
        B = F[:, lead[:k]]  # directions in unit-table coefficients
        errs = []
        for name in TESTS:
            hu = h[name] / norms  # (3, q)
            best = np.inf
            for m in range(M) if trend else [-1]:
                e = 0.0
                for c in range(3):
                    # Columns: the k directions, then the trend table of channel c.
                    if m < 0:
                        A, r, tc = B.T @ Gu @ B, B.T @ hu[c], tt[name][c]
                    else:
                        t = np.zeros(Gu.shape[0])
                        t[3 * m + c] = 1.0
                        Bt = np.column_stack([B, t])
                        A, r, tc = Bt.T @ Gu @ Bt, Bt.T @ hu[c], tt[name][c]
                    u = np.linalg.lstsq(A, r, rcond=1e-12)[0]
                    e += tc - r @ u
                best = min(best, e)
            errs.append(100 * float(np.sqrt(max(best, 0.0) / tt[name].sum())))
        out[k] = errs
    return out


def sparse_bounds(G, h, tt, *, sizes=DIMENSIONS[:-1]) -> dict[int, list[float]]:
    """Relative RMS (%) per test material of the best s-table fit found by orthogonal matching
    pursuit over every valid bin, the support shared by the three channels (chosen knowing the
    truth: what a sparse-recovery method could at best find)."""
    norms = np.sqrt(np.diag(G))
    norms = np.where(norms > 0, norms, 1.0)
    Gu = G / np.outer(norms, norms)
    out: dict[int, list[float]] = {s: [] for s in sizes}
    for name in TESTS:
        hu = h[name] / norms  # (3, q)
        support: list[int] = []
        U = np.zeros((0, 3))
        for s in range(1, max(sizes) + 1):
            score = np.sum((hu - (Gu[:, support] @ U).T) ** 2, axis=0)
            score[support] = -1.0
            support.append(int(np.argmax(score)))
            A = Gu[np.ix_(support, support)]
            U = np.linalg.solve(A + 1e-12 * np.eye(len(support)), hu[:, support].T)  # (s, 3)
            if s in out:
                e = tt[name].sum() - np.sum(hu[:, support] * U.T)
                out[s].append(100 * float(np.sqrt(max(e, 0.0) / tt[name].sum())))
    return out


def _network_inputs(shape: tuple[int, int, int]) -> np.ndarray:
    """(θh, θd, φd, 5): sin θh, cos θh and the difference vector at the tabulation positions
    (docs/reference-facts.md: θh = (i/90)²·π/2, θd = j/90·π/2, φd = k/180·π); the constant 0 input
    is left out."""
    i, j, k = np.meshgrid(*[np.arange(s, dtype=np.float64) for s in shape], indexing="ij")
    th = (i / shape[0]) ** 2 * np.pi / 2
    td = j / shape[1] * np.pi / 2
    pd = k / shape[2] * np.pi
    s = np.sin(td)
    return np.stack([np.sin(th), np.cos(th), s * np.cos(pd), s * np.sin(pd), np.cos(td)], -1)


def oracle_errors(
    f: np.ndarray, t: np.ndarray, valid: np.ndarray, x: np.ndarray
) -> dict[str, float]:
    """Relative RMS (%) of the estimate ``f`` (3, θh, θd, φd) after each oracle correction."""
    f = np.where(valid, f, 0.0)
    t = np.where(valid, t, 0.0)
    t2 = float(np.sum(t**2))
    nh, nd, npd = valid.shape
    cell = np.arange(nh * nd).reshape(nh, nd, 1).repeat(npd, axis=2)
    block = cell * 9 + np.arange(npd)[None, None, :] // 20
    strip = np.zeros_like(valid)
    strip[STRIP] = True
    strip &= valid

    def rel(g):
        return 100 * float(np.sqrt(np.sum((g - t) ** 2) / t2))

    def scaled(mask, labels):
        g = f.copy()
        lab = labels[mask]
        for c in range(3):
            fc, tc = f[c][mask], t[c][mask]
            num = np.bincount(lab, fc * tc)
            den = np.bincount(lab, fc * fc)
            g[c][mask] = fc * np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)[lab]
        return rel(g)

    def loglinear(mask, order):
        X = x[mask]
        cols = [np.ones(len(X))] + [X[:, a] for a in range(5)]
        if order == 2:
            cols += [X[:, a] * X[:, b] for a in range(5) for b in range(a, 5)]
        D = np.stack(cols, 1)
        g = f.copy()
        for c in range(3):
            fc, tc = f[c][mask], t[c][mask]
            ok = (fc > 1e-6) & (tc > 1e-6)
            # ln(t/f) fitted with weights f: to first order the squared error f²·(ln t/f − z)².
            coef = np.linalg.lstsq(D[ok] * fc[ok, None], np.log(tc[ok] / fc[ok]) * fc[ok])[0]
            g[c][mask] = fc * np.exp(D @ coef)
        return rel(g)

    return {
        "fit": rel(f),
        "one scale": scaled(valid, np.zeros(valid.shape, dtype=np.intp)),
        "(θh,θd) scales, strip": scaled(strip, cell),
        "(θh,θd) scales": scaled(valid, cell),
        "(θh,θd,φd/20°) scales": scaled(valid, block),
        "exp(c+v·x), strip": loglinear(strip, 1),
        "exp(2nd order), strip": loglinear(strip, 2),
    }


def _row(label: str, errs) -> str:
    return f"{label:28s}" + "".join(f"{e:8.2f}" for e in errs) + f"   median {np.median(errs):5.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--zip", default=str(corpus_mod.SHARED_NBRDF_ZIP))
    ap.add_argument("--corpus", default="/tmp/corpus96", help="built here if missing")
    ap.add_argument("--n", type=int, default=100, help="samples of the plan in part 2")
    ap.add_argument("--model", default="tables", choices=lincomb.MODELS)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--objective",
        default="relative",
        choices=metrics.OBJECTIVES,
        help="part 1's metric: relative RMS, or cosine-weighted RMS with the prior learned there",
    )
    ap.add_argument("--part", default="1,2", help="which parts to run")
    args = ap.parse_args(argv)
    path = Path(args.corpus)
    if not (path / corpus_mod.JSON_NAME).is_file():
        corpus_mod.build(f"nbrdf:{args.zip}", path, exclude=corpus_mod.PAPER_TEST_MATERIALS)
    corp = corpus_mod.load(path)
    truths = {n: nbrdf.decode(nbrdf.load_network(args.zip, n)) for n in TESTS}
    t0 = time.perf_counter()
    parts = set(args.part.split(","))
    header = f"{'':28s}" + "".join(f"{n[:7]:>8s}" for n in TESTS)
    if "1" in parts:
        G, h, tt = gram_products(corp, truths, objective=args.objective)
        F = tables_prior.prior_factor(corp, objective=args.objective)
        print(f"Gram pass and prior: {time.perf_counter() - t0:.0f} s\n")
        metric = "relative RMS" if args.objective == "relative" else "cosine-weighted RMS"
        print(f"1. All-bins fits in the k leading prior directions, and of s tables ({metric} %)")
        print(header)
        for trend in (False, True):
            for k, errs in subspace_bounds(G, h, tt, F, trend=trend).items():
                print(_row(f"k = {k}" + (" + trend" if trend else ""), errs))
        for k, errs in sparse_bounds(G, h, tt).items():
            print(_row(f"{k} tables (oracle OMP)", errs))
    if "2" not in parts:
        return 0
    print(f"\n2. {args.n}-sample plan ({args.model}, seed {args.seed}) and oracle corrections (%)")
    print(header)
    plan = lincomb.build_plan(
        corp, args.n, model=args.model, rng=np.random.default_rng(args.seed), name="few"
    )
    valid = corp.grid.valid
    x = _network_inputs(valid.shape)
    table: dict[str, list[float]] = {}
    for truth in truths.values():
        est = reconstruct(plan.method, sample(truth, plan), plan=plan, corpus=corp)
        f = np.nan_to_num(np.asarray(est.values, dtype=np.float64))
        t = np.nan_to_num(np.asarray(truth.values, dtype=np.float64))
        for label, e in oracle_errors(f, t, valid, x).items():
            table.setdefault(label, []).append(e)
    for label, errs in table.items():
        print(_row(label, errs))
    cells = int(valid.shape[0] * valid.shape[1])
    print(f"\n(θh,θd) scales: {cells} per channel; (θh,θd,φd/20°): {cells * 9}; log-linear 6 / 21")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
