"""Study: linear combination (Matusik et al. 2003 §7) and log-mapped PCA (Nielsen et al. 2015)
on the paper's four held-out materials, against the number of samples and with noise.

Builds (once) a full-resolution corpus of the shared Neural-BRDF zip without the four test
materials, decodes the test materials, and for each method and sample count: builds a plan,
samples each material at it (optionally with multiplicative noise), reconstructs and compares.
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

from core import corpus as corpus_mod
from core import lincomb, metrics, nbrdf, pca
from core.reconstruct import reconstruct, sample

TESTS = ("dark-red-paint", "gold-paint", "specular-orange-phenolic", "alum-bronze")
PAPER = {
    "dark-red-paint": 1.8,
    "gold-paint": 1.8,
    "specular-orange-phenolic": 4.3,
    "alum-bronze": 2.5,
}  # linear combination from 800 samples, %


def oracle(corp, truths) -> dict[str, float]:
    """Best possible linear combination: least squares over every row (relative RMS)."""
    A = np.asarray(corp.values).reshape(len(corp), -1)
    G = A.astype(np.float64) @ A.T.astype(np.float64)
    out = {}
    for name, t in truths.items():
        v = np.nan_to_num(t.values).reshape(-1)
        c = np.linalg.lstsq(G, A @ v, rcond=None)[0]
        est = t.with_values(np.where(t.grid.valid, lincomb.combine(corp, c), np.nan))
        out[name] = metrics.relative_rms(est, t)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--zip", default=str(corpus_mod.SHARED_NBRDF_ZIP))
    ap.add_argument("--corpus", default="/tmp/corpus96", help="built here if missing")
    ap.add_argument("--lincomb-n", default="100,200,400,800")
    ap.add_argument("--pca-n", default="20,50,100,200,400", help="bins (3 samples each)")
    ap.add_argument("--noise", default="0,0.02")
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

    def evaluate(label: str, plan, n_samples: int, noise: float, **opts) -> None:
        for name, truth in truths.items():
            rng = np.random.default_rng(args.seed + 100)
            measured = sample(truth, plan, noise=noise, rng=rng)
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
    timings = {}
    best = oracle(corp, truths)
    for name in TESTS:
        rows.append(
            {
                "method": "lincomb-oracle",
                "samples": 0,
                "noise": 0.0,
                "material": name,
                "relative_rms": best[name],
            }
        )
    for n in (int(x) for x in args.lincomb_n.split(",")):
        t = time.perf_counter()
        plan = lincomb.build_plan(corp, n, rng=np.random.default_rng(args.seed), name=f"lc{n}")
        timings[f"lincomb plan n={n}"] = time.perf_counter() - t
        for noise in noises:
            evaluate("lincomb", plan, n, noise)
    t = time.perf_counter()
    pca.basis(corp)
    timings["pca basis"] = time.perf_counter() - t
    for n in (int(x) for x in args.pca_n.split(",")):
        t = time.perf_counter()
        plan = pca.build_plan(corp, n, rng=np.random.default_rng(args.seed))
        timings[f"pca plan n={n} bins"] = time.perf_counter() - t
        for noise in noises:
            evaluate("pca", plan, 3 * n, noise)

    print(
        f"{'method':15s} {'samples':>7s} {'noise':>5s} "
        + " ".join(f"{n[:14]:>14s}" for n in TESTS)
        + f" {'median':>7s}  (relative RMS %; cosine-weighted %; log RMSE)"
    )
    print(
        f"{'paper lincomb':15s} {800:7d} {0:5.2f} "
        + " ".join(f"{PAPER[n]:14.2f}" for n in TESTS)
        + f" {np.median(list(PAPER.values())):7.2f}"
    )
    keys = sorted(
        {(r["method"], r["samples"], r["noise"]) for r in rows}, key=lambda k: (k[0], k[2], k[1])
    )
    for key in keys:
        sel = {r["material"]: r for r in rows if (r["method"], r["samples"], r["noise"]) == key}
        rel = [sel[n]["relative_rms"] * 100 for n in TESTS]
        line = f"{key[0]:15s} {key[1]:7d} {key[2]:5.2f} " + " ".join(f"{v:14.2f}" for v in rel)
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
        print(f"{k:32s} {v:7.2f} s")
    print(
        f"peak memory (max RSS)            "
        f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6:7.2f} GB"
    )
    if args.out:
        args.out.write_text(json.dumps({"rows": rows, "timings": timings}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
