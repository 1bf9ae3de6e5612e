"""Study: linear combination (Matusik et al. 2003 §7) and log-mapped PCA (Nielsen et al. 2015)
on the paper's four held-out materials, against the number of samples and with noise.

Linear combination: the paper's model (``materials``) and the per-channel combination of all
corpus tables (``tables``), each with the energy or the leverage draw, and both models' bounds
(least squares over every row). Builds (once) a full-resolution corpus of the shared
Neural-BRDF zip without the four test materials, decodes the test materials, and for each
method and sample count: builds a plan, samples each material at it (optionally with
multiplicative noise), reconstructs and compares.
Prints a table; writes nothing unless ``--out FILE.json`` is given.

    .venv/bin/python benchmarks/study_lincomb_pca.py --corpus /tmp/corpus96
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import metrics, plans
from core.materials import corpus as corpus_mod
from core.materials import nbrdf
from core.reconstruction import lincomb, pca
from core.reconstruction.reconstruct import reconstruct, sample

TESTS = ("dark-red-paint", "gold-paint", "specular-orange-phenolic", "alum-bronze")
PAPER = {
    "dark-red-paint": 1.8,
    "gold-paint": 1.8,
    "specular-orange-phenolic": 4.3,
    "alum-bronze": 2.5,
}  # linear combination from 800 samples, %


def gram_products(corp, truths, *, objective: str = "relative", chunk: int = 1 << 16):
    """One chunked float64 pass over the valid bins: the Gram matrix G (3·M, 3·M) of the corpus
    tables, their products h[name] (3, 3·M) with each truth channel, and ‖t_o‖² tt[name] (3,).
    The error of table coefficients W (3, 3·M) is then Σ_o (W_o G W_o − 2 W_o h_o + ‖t_o‖²)
    without forming any table. ``objective="cosine"``: every bin weighted by cos θi·cos θo
    (``core.metrics.objective_weights``), so the errors are cosine-weighted RMS."""
    flat = corp.values.reshape(3 * len(corp), -1)
    weight = metrics.objective_weights(corp.grid, objective)
    valid = weight > 0
    T = {k: np.nan_to_num(t.values).reshape(3, -1) for k, t in truths.items()}
    p = flat.shape[0]
    G = np.zeros((p, p))
    h = {k: np.zeros((3, p)) for k in T}
    tt = {k: np.zeros(3) for k in T}
    for s in range(0, flat.shape[1], chunk):
        w = weight[s : s + chunk]
        B = np.array(flat[:, s : s + chunk], dtype=np.float64)
        B[:, ~valid[s : s + chunk]] = 0.0
        B *= w
        G += B @ B.T
        for k, t in T.items():
            tk = np.where(valid[s : s + chunk], t[:, s : s + chunk], 0.0) * w
            h[k] += tk @ B.T
            tt[k] += np.sum(tk**2, axis=1)
    return G, h, tt


def oracles(corp, truths) -> dict[str, dict[str, float]]:
    """Best possible fits, least squares over *every* row, of both models (relative RMS)."""
    G, h, tt = gram_products(corp, truths)
    p = G.shape[0]
    T = truths

    def err(k, W):
        e = sum(W[o] @ G @ W[o] - 2 * W[o] @ h[k][o] + tt[k][o] for o in range(3))
        return float(np.sqrt(max(e, 0.0) / tt[k].sum()))

    # Solved for unit-norm tables (materials), so the rcond cut does not depend on brightness.
    nt = np.sqrt(np.diag(G))
    nt = np.where(nt > 0, nt, 1.0)
    Gn = G / np.outer(nt, nt)
    Gm = sum(G[c::3, c::3] for c in range(3))  # shared coefficients: Σ_c of the channel Grams
    nm = np.sqrt(np.diag(Gm))
    nm = np.where(nm > 0, nm, 1.0)
    out: dict[str, dict[str, float]] = {"materials": {}, "tables": {}}
    for k in T:
        rhs = sum(h[k][o][o::3] for o in range(3)) / nm
        c = np.linalg.lstsq(Gm / np.outer(nm, nm), rhs, rcond=1e-12)[0] / nm
        W = np.zeros((3, p))
        for o in range(3):
            W[o, o::3] = c
        out["materials"][k] = err(k, W)
        W = np.stack([np.linalg.lstsq(Gn, h[k][o] / nt, rcond=1e-12)[0] / nt for o in range(3)])
        out["tables"][k] = err(k, W)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--zip", default=str(corpus_mod.SHARED_NBRDF_ZIP))
    ap.add_argument("--corpus", default="/tmp/corpus96", help="built here if missing")
    ap.add_argument("--lincomb-n", default="100,200,400,800")
    ap.add_argument(
        "--lincomb-models",
        default="materials:energy,materials:leverage,tables:leverage,tables-squared:leverage",
        help="MODEL:SAMPLING[:OBJECTIVE] of the lincomb rows (core.reconstruction.lincomb.MODELS, "
        "SAMPLINGS, "
        "core.metrics.OBJECTIVES; objective relative unless given)",
    )
    ap.add_argument(
        "--pca-n", default="20,50,100,200,400", help="bins (3 samples each); empty: no PCA"
    )
    ap.add_argument("--noise", default="0,0.02")
    ap.add_argument(
        "--rgb",
        action="store_true",
        help="also fit each lincomb plan from R, G and B at its bins, as a scan measures them",
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, help="write the rows as JSON here")
    args = ap.parse_args(argv)

    path = Path(args.corpus)
    if not (path / corpus_mod.JSON_NAME).is_file():
        t = time.perf_counter()
        corpus_mod.build(f"nbrdf:{args.zip}", path, exclude=corpus_mod.PAPER_TEST_MATERIALS)
        print(f"corpus built in {time.perf_counter() - t:.0f} s")
    corp = corpus_mod.load(path)
    truths = {n: nbrdf.decode(nbrdf.load_network(args.zip, n)) for n in TESTS}
    rows: list[dict] = []

    def evaluate(label: str, plan, n_samples: int, noise: float, *, at=None, **opts) -> None:
        for name, truth in truths.items():
            rng = np.random.default_rng(args.seed + 100)
            measured = sample(truth, at or plan, noise=noise, rng=rng)
            t = time.perf_counter()
            est = reconstruct(plan.method, measured, plan=plan, corpus=corp, **opts)
            dt = time.perf_counter() - t
            m = metrics.compare(est, truth)
            rows.append(
                {
                    "method": label,
                    "samples": n_samples,
                    "noise": noise,
                    "material": name,
                    "reconstruct_s": dt,
                    **{k: m[k] for k in ("relative_rms", "cosine_weighted_rms", "log_rmse")},
                }
            )

    noises = [float(x) for x in args.noise.split(",")]
    timings: dict[str, float] = {}
    t = time.perf_counter()
    best = oracles(corp, truths)
    timings["oracles (one pass)"] = time.perf_counter() - t
    for model, errs in best.items():
        for name in TESTS:
            rows.append(
                {
                    "method": f"oracle-{model}",
                    "samples": 0,
                    "noise": 0.0,
                    "material": name,
                    "relative_rms": errs[name],
                }
            )
    for spec in args.lincomb_models.split(","):
        model, sampling, *rest = spec.split(":")
        objective = rest[0] if rest else "relative"
        # The energy draw from a 200,000-row pool reproduces the plans of the first study.
        pool = 200_000 if (model, sampling) == ("materials", "energy") else None
        for n in (int(x) for x in args.lincomb_n.split(",")):
            t = time.perf_counter()
            plan = lincomb.build_plan(
                corp,
                n,
                model=model,
                sampling=sampling,
                objective=objective,
                pool=pool,
                rng=np.random.default_rng(args.seed),
                name=f"lc{n}",
            )
            timings[f"lincomb {spec} plan n={n}"] = time.perf_counter() - t
            for noise in noises:
                # The default model and draw keep the label plot_study.py colours.
                default = (model, sampling, objective) == ("tables", "leverage", "relative")
                label = f"lincomb-{model}-{sampling}" + ("" if not rest else f"-{objective}")
                evaluate("lincomb" if default else label, plan, n, noise)
                if args.rgb:  # what a scan gives: R, G and B at every plan bin
                    scan = plans.Plan(plan.name, "scan", plan.grid, np.unique(plan.bins))
                    evaluate(f"{label}-rgb", plan, 3 * scan.bins.size, noise, at=scan)
    if args.pca_n:
        t = time.perf_counter()
        pca.basis(corp)
        timings["pca basis"] = time.perf_counter() - t
    for n in (int(x) for x in args.pca_n.split(",") if x):
        t = time.perf_counter()
        plan = pca.build_plan(corp, n, rng=np.random.default_rng(args.seed))
        timings[f"pca plan n={n} bins"] = time.perf_counter() - t
        for noise in noises:
            evaluate("pca", plan, 3 * n, noise)

    print(
        f"{'method':26s} {'samples':>7s} {'noise':>5s} "
        + " ".join(f"{n[:14]:>14s}" for n in TESTS)
        + f" {'median':>7s}  (relative RMS %; cosine-weighted %; log RMSE)"
    )
    print(
        f"{'paper lincomb':26s} {800:7d} {0:5.2f} "
        + " ".join(f"{PAPER[n]:14.2f}" for n in TESTS)
        + f" {np.median(list(PAPER.values())):7.2f}"
    )
    keys = sorted(
        {(r["method"], r["samples"], r["noise"]) for r in rows}, key=lambda k: (k[0], k[2], k[1])
    )
    for key in keys:
        sel = {r["material"]: r for r in rows if (r["method"], r["samples"], r["noise"]) == key}
        rel = [sel[n]["relative_rms"] * 100 for n in TESTS]
        line = f"{key[0]:26s} {key[1]:7d} {key[2]:5.2f} " + " ".join(f"{v:14.2f}" for v in rel)
        line += f" {np.median(rel):7.2f}"
        if "log_rmse" in sel[TESTS[0]]:
            cw = [sel[n]["cosine_weighted_rms"] * 100 for n in TESTS]
            lg = [sel[n]["log_rmse"] for n in TESTS]
            line += "  cos " + "/".join(f"{v:.1f}" for v in cw)
            line += "  log " + "/".join(f"{v:.3f}" for v in lg)
        print(line)
    rec = {}
    for r in rows:
        if "reconstruct_s" in r:
            rec.setdefault(r["method"], []).append(r["reconstruct_s"])
    for k, v in {
        **timings,
        **{f"{m} reconstruct (median)": np.median(t) for m, t in rec.items()},
    }.items():
        print(f"{k:40s} {v:7.2f} s")
    print(
        f"{'peak memory (max RSS)':40s} "
        f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:7.2f} GB"
    )
    if args.out:
        args.out.write_text(json.dumps({"rows": rows, "timings": timings}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
