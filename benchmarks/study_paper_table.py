"""Reproduce the paper's section 8 table, and error against the number of samples.

Corpus: the shared MERL set (Neural-BRDF fits) without the paper's four test materials.
For each test material: the CWB representation error, CWB reconstruction and pull-push
from the CWB plan's samples, and (when those methods exist) linear combination from the
800-point plan and our PCA method — in all three metrics, beside the paper's numbers.
Then the error against the plan size (CWB precision 2-8 %), and with 1-3 % noise.

Run: ``.venv/bin/python benchmarks/study_paper_table.py [--work DIR]`` (~15 min on 2 cores,
plus ~15 min once for the corpus residuals of ``--outside prior``; the corpus, analyses,
residuals and plans are cached in DIR, default /tmp/brdflab-study).
Prints markdown tables; writes nothing into the repository.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from core import metrics, plans
from core.materials import corpus as corpora
from core.materials import nbrdf
from core.reconstruction import cwb_solve
from core.reconstruction.cwb import CwbAnalysis, analyze_many, project, residual_stats
from core.reconstruction.reconstruct import reconstruct, sample

ZIP = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "merl_nbrdf.zip"
TEST = ("dark-red-paint", "gold-paint", "specular-orange-phenolic", "alum-bronze")
PAPER = {  # % relative error, section 8: representation, CWB, pull-push, linear combination
    "dark-red-paint": (0.7, 1.0, 0.6, 1.8),
    "gold-paint": (0.9, 1.3, 0.9, 1.8),
    "specular-orange-phenolic": (2.1, 3.2, 2.5, 4.3),
    "alum-bronze": (1.2, 1.2, 1.1, 2.5),
}
PRECISIONS = (0.02, 0.03, 0.05, 0.08)


def cwb_plans(
    work: Path, c: corpora.Corpus, positions: str, outside: str, precisions: tuple[float, ...]
) -> dict[float, tuple[CwbAnalysis, plans.Plan]]:
    """The CWB analyses and plans at each precision, cached in ``work``.

    ``cwb-P.npz``: the paper's plans (centre positions, no prior; they hold the analyses' indices).
    ``score-P.npy`` / ``prior-P.npy``: the corpus residual energy and mean
    (``core.reconstruction.cwb.residual_stats``); ``cwb-POSITIONS-OUTSIDE-P.npz`` the plans built
    with them.
    """
    out = {}
    missing = [p for p in precisions if not (work / f"cwb-{p:g}.npz").is_file()]
    if missing:
        t = time.perf_counter()
        analyses = analyze_many(
            ((n, c.values[i]) for i, n in enumerate(c.names)),
            c.grid,
            precisions=tuple(missing),
            progress=lambda d, n: print(f"\r  analysis {d}/{len(c)}", end="", flush=True),
        )
        print(
            f"\r  analysis of {len(c)} materials at {len(missing)} precisions: "
            f"{time.perf_counter() - t:.0f} s"
        )
        for a in analyses:
            cwb_solve.build_plan(a, name=f"cwb-{a.precision:g}").save(
                work / f"cwb-{a.precision:g}.npz"
            )
    for p in precisions:
        plan = plans.load(work / f"cwb-{p:g}.npz")
        a = CwbAnalysis(
            plan.data["cwb_indices"],
            int(plan.data["cube_side"][0]),
            plan.grid,
            np.zeros((0, 3)),
            [],
            p,
            "linear",
            "haar",
        )
        out[p] = (a, plan)
    if positions == "centre" and outside == "zero":
        return out
    missing = [p for p in precisions if not (work / f"prior-{p:g}.npy").is_file()]
    if missing:
        t = time.perf_counter()
        stats = residual_stats(
            ((n, c.values[i]) for i, n in enumerate(c.names)), [out[p][0] for p in missing]
        )
        print(f"  corpus residuals at {len(missing)} precisions: {time.perf_counter() - t:.0f} s")
        for p, (energy, mean) in zip(missing, stats, strict=True):
            np.save(work / f"score-{p:g}.npy", energy.astype(np.float32))
            np.save(work / f"prior-{p:g}.npy", mean.astype(np.float32))
    for p in precisions:
        path = work / f"cwb-{positions}-{outside}-{p:g}.npz"
        if not path.is_file():
            score = np.load(work / f"score-{p:g}.npy").astype(np.float64)
            prior = np.load(work / f"prior-{p:g}.npy").astype(np.float64)
            cwb_solve.build_plan(
                out[p][0],
                name=path.stem,
                score=score if positions == "corpus" else None,
                prior=prior if outside == "prior" else None,
            ).save(path)
        out[p] = (out[p][0], plans.load(path))
    return out


def pct(x: float) -> str:
    return f"{100 * x:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/brdflab-study", type=Path)
    ap.add_argument("--out", type=Path, help="also write the rows as JSON (for plot_study.py)")
    ap.add_argument(
        "--positions",
        choices=("corpus", "centre"),
        default="centre",
        help="CWB sample positions: box centres (default) or the least corpus residual "
        "energy (core.reconstruction.cwb.residual_energy)",
    )
    ap.add_argument(
        "--outside",
        choices=("prior", "zero"),
        default="prior",
        help="what the CWB solve assumes outside the CWB: the corpus's mean residual "
        "(default; core.reconstruction.cwb.residual_mean) or 0 (the paper)",
    )
    ap.add_argument(
        "--precisions",
        default=",".join(f"{p:g}" for p in PRECISIONS),
        help="CWB precisions to sweep, comma-separated (must include 0.03)",
    )
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    cdir = args.work / "corpus"
    if not (cdir / "corpus.json").is_file():
        corpora.build(f"nbrdf:{ZIP}", cdir, exclude=TEST)
    c = corpora.load(cdir)
    precisions = tuple(float(p) for p in args.precisions.split(","))
    if 0.03 not in precisions:
        ap.error("--precisions must include 0.03 (the table's plan)")
    cwb = cwb_plans(args.work, c, args.positions, args.outside, precisions)
    analysis, plan = cwb[0.03]
    truths = {net.name: nbrdf.decode(net) for net in nbrdf.iter_networks(ZIP, TEST)}

    print(
        f"\n## Section 8 table (corpus {len(c)} materials; CWB plan {plan.bins.size:,} bins, "
        f"{plan.meta['cwb_size']:,} coefficients)\n"
    )
    print(
        "| material | CWB repr. | CWB recon. | pull-push "
        "| paper: repr. / CWB / pull-push / lin. comb. |"
    )
    print("| --- | --- | --- | --- | --- |")
    rows = {}
    for name, truth in truths.items():
        measured = sample(truth, plan)
        rep = metrics.compare(project(truth.values, analysis), truth)
        t = time.perf_counter()
        rec = metrics.compare(reconstruct("cwb", measured, plan=plan), truth)
        t_cwb = time.perf_counter() - t
        t = time.perf_counter()
        pp = metrics.compare(reconstruct("pullpush", measured, plan=plan), truth)
        t_pp = time.perf_counter() - t
        rows[name] = (rep, rec, pp)
        cells = [
            f"{pct(m['relative_rms'])} / {pct(m['cosine_weighted_rms'])} / {m['log_rmse']:.4f}"
            for m in (rep, rec, pp)
        ]
        paper = " / ".join(f"{v:g}" for v in PAPER[name])
        print(f"| {name} | {' | '.join(cells)} | {paper} |")
    med = [np.median([100 * rows[n][k]["relative_rms"] for n in rows]) for k in range(3)]
    print(
        f"| median relative RMS | {med[0]:.2f} | {med[1]:.2f} | {med[2]:.2f} "
        "| 1.05 / 1.25 / 1.0 / 2.15 |"
    )
    print(
        f"\ncells: relative RMS % / cosine-weighted RMS % / log-RMSE. "
        f"Times: CWB solve {t_cwb:.1f} s, pull-push {t_pp:.1f} s (last material)."
    )

    records: list[dict] = []

    def record(method: str, pl: plans.Plan, noise: float, name: str, m: dict | float) -> None:
        rel = m if isinstance(m, float) else m["relative_rms"]
        records.append(
            {
                "method": method,
                "samples": pl.n_samples,
                "bins": int(pl.bins.size),
                "noise": noise,
                "material": name,
                "relative_rms": float(rel),
            }
        )

    for name, (_, rec, pp) in rows.items():
        record("cwb", plan, 0.0, name, rec)
        record("pullpush", plan, 0.0, name, pp)

    print("\n## Error against plan size (median relative RMS % over the four)\n")
    print("| CWB precision | bins measured | CWB recon. | pull-push |")
    print("| --- | --- | --- | --- |")
    for p, (_, pl) in cwb.items():
        errs = {m: [] for m in ("cwb", "pullpush")}
        for truth in truths.values():
            measured = sample(truth, pl)
            for m in errs:
                errs[m].append(metrics.relative_rms(reconstruct(m, measured, plan=pl), truth))
                record(m, pl, 0.0, truth.name, errs[m][-1])
        print(
            f"| {100 * p:g} % | {pl.bins.size:,} | {100 * np.median(errs['cwb']):.2f} | "
            f"{100 * np.median(errs['pullpush']):.2f} |"
        )

    print(
        "\n## With multiplicative sample noise "
        "(median relative RMS % over the four, 3 % CWB plan)\n"
    )
    print("| noise | CWB recon. | pull-push |")
    print("| --- | --- | --- |")
    for noise in (0.01, 0.02, 0.03):
        errs = {m: [] for m in ("cwb", "pullpush")}
        for k, truth in enumerate(truths.values()):
            measured = sample(truth, plan, noise=noise, rng=np.random.default_rng(k))
            for m in errs:
                errs[m].append(metrics.relative_rms(reconstruct(m, measured, plan=plan), truth))
                record(m, plan, noise, truth.name, errs[m][-1])
        print(
            f"| {100 * noise:g} % | {100 * np.median(errs['cwb']):.2f} | "
            f"{100 * np.median(errs['pullpush']):.2f} |"
        )
    if args.out:
        args.out.write_text(json.dumps({"rows": records}, indent=1))


if __name__ == "__main__":
    main()
