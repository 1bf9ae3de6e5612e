"""Photo plans at full MERL resolution: the ideal of photos-K for the paper's four materials.

For each rig (the simulated rig, whose 320×240 camera sees the sphere ~102 binned pixels across,
and the same rig with a lab camera, 2448×2048 with the sphere filling ~80 % of the height: ~819
binned pixels), this builds photos-K for K in ``--photos`` from the corpus (the paper's four
materials held out of it; greedy + exchange by leave-one-material-out, ``core.planning``), then
samples each paper material as the plan's photos would (``core.planning.ideal``: the truth at
every bin they see, with the noise of a trimmed mean of that many samples of ``--noise`` each, and
one footprint mean per θd below the camera's footprint) and reconstructs with

- ``footprint-fit`` (the plan's method),
- ``footprint-fit`` without the footprint equations (the sub-footprint bins then unseen),
- ``pullpush`` (no corpus),
- ``lincomb`` without a plan (every measured bin a row, the paper's materials model),
- ``footprint-fit`` from K evenly spaced arm angles (what the choice of angles gives),

and prints the cosine-weighted RMS (what a renderer sees, the target's metric), the relative RMS
below the grazing limit, the relative RMS over the whole table and the log RMSE, per material,
with the median over the four. The plans' own predictions (leave-one-out over the corpus) are
printed beside them.

Usage (tens of minutes; run it in the background)::

    nohup .venv/bin/python benchmarks/study_photos.py --out /tmp/study-photos \\
        > /tmp/study-photos.log 2>&1 &

Numbers: ``docs/photo-plans.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from core import metrics  # noqa: E402
from core.acquisition.binning import BinningOptions  # noqa: E402
from core.materials import corpus as corpora  # noqa: E402
from core.materials import nbrdf  # noqa: E402
from core.materials.corpus import PAPER_TEST_MATERIALS, SHARED_NBRDF_ZIP  # noqa: E402
from core.planning import ideal as photo_ideal  # noqa: E402
from core.planning.build import build_photo_plans, candidates  # noqa: E402
from core.planning.footprint import footprint_theta_h  # noqa: E402
from core.planning.photo_plan import PhotoPlan, coverage  # noqa: E402
from core.reconstruction.reconstruct import reconstruct  # noqa: E402
from devices.config import load_rig  # noqa: E402

CORPUS_CACHES = ("/tmp/brdflab-cwb-holes/90x90x180/corpus", "/tmp/corpus96")
METRICS = (
    ("cosine_weighted_rms", "cos"),
    ("relative_rms_below_grazing", "rel<graz"),
    ("relative_rms", "rel"),
    ("log_rmse", "log"),
)


def lab_rig(folder: Path) -> Path:
    """The simulated rig with a 2448×2048 lab camera; the 25.4 mm sphere ~80 % of the height."""
    text = (REPO / "resources" / "rigs" / "sim.toml").read_text()
    fx = 0.8 * 2048 * 1000.0 / 25.4
    camera = (
        "[geometry.camera]\nwidth = 2448\nheight = 2048\n"
        f"fx = {fx:.1f}\nfy = {fx:.1f}\ncx = 1223.5\ncy = 1023.5\n"
        "distortion = [0.0, 0.0, 0.0, 0.0, 0.0]\n"
    )
    text = re.sub(r"\[geometry\.camera\].*?distortion = \[[^\]]*\]\n", camera, text, flags=re.S)
    text = text.replace('name = "sim"', 'name = "sim-lab-camera"')
    path = folder / "sim-lab-camera.toml"
    path.write_text(text)
    return path


def corpus_folder(args, work: Path) -> Path:
    if args.corpus:
        return Path(args.corpus)
    for c in CORPUS_CACHES:
        try:
            k = corpora.load(c)
        except Exception:
            continue
        if k.grid.shape == (90, 90, 180) and set(k.excluded) >= set(PAPER_TEST_MATERIALS):
            return Path(c)
    out = work / "corpus"
    print(f"building the 96-material corpus in {out} (minutes)", flush=True)
    corpora.build(f"nbrdf:{SHARED_NBRDF_ZIP}", out, exclude=PAPER_TEST_MATERIALS)
    return out


def truths(grid) -> dict:
    out = {}
    for net in nbrdf.iter_networks(SHARED_NBRDF_ZIP, PAPER_TEST_MATERIALS):
        values = np.empty((3, *grid.shape))
        nbrdf.decode_values(net, grid, out=values, invalid=np.nan)
        from core.brdf import TabulatedBrdf

        out[net.name] = TabulatedBrdf(values, name=net.name)
    return out


def scores(estimate, truth, grazing: float) -> dict:
    s = metrics.compare(estimate, truth)
    keep = truth.grid.theta_d_below(grazing)[None, :, None]
    cut = np.where(keep, truth.values, np.nan)
    s["relative_rms_below_grazing"] = float(metrics.relative_rms(estimate, cut))
    return {k: float(s[k]) for k, _ in METRICS}


def even_plan(plan: PhotoPlan, bench, corpus_grid, limits, step) -> PhotoPlan:
    """K arm angles evenly spread over the candidates whose photos see the sphere."""
    cands = candidates(limits, step)
    theta = footprint_theta_h(bench)
    lo, hi = 10.0, min(150.0, float(np.max(np.abs(cands))))
    k = plan.k
    angles = [60.0] if k == 1 else list(np.linspace(lo, hi, k).round())
    angles = [math.copysign(a, cands[0]) for a in angles]
    cov = coverage(bench, corpus_grid, angles, theta_fp=theta)
    meta = {**plan.meta, "selection": {"how": "even"}}
    return PhotoPlan.from_coverage(f"even-{k}", cov, range(k), meta=meta)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--corpus", help="96-material corpus folder (default: a cache, else built)")
    ap.add_argument("--photos", default="1,2,3,5,10,20")
    ap.add_argument("--rigs", default="sim,lab", help="sim, lab or rig files, comma-separated")
    ap.add_argument("--noise", type=float, default=photo_ideal.DEFAULT_NOISE)
    ap.add_argument("--loo-materials", type=int, default=16)
    ap.add_argument("--predict-materials", type=int, default=24)
    ap.add_argument("--extra-at", default="3,20", help="K for the slower comparisons")
    ap.add_argument("--out", default=None, help="folder for the plans and results.json")
    args = ap.parse_args()
    ks = [int(k) for k in args.photos.split(",")]
    extra = {int(k) for k in args.extra_at.split(",")}
    work = Path(args.out or tempfile.mkdtemp(prefix="study-photos-"))
    work.mkdir(parents=True, exist_ok=True)
    c = corpora.load(corpus_folder(args, work))
    print(f"corpus {c.path}: {len(c)} materials on {c.grid}; held out: {', '.join(c.excluded)}")
    truth = truths(c.grid)
    grazing = math.degrees(math.acos(BinningOptions().min_cos))
    results: dict = {"corpus": str(c.path), "noise": args.noise, "rigs": {}}
    for rig_spec in args.rigs.split(","):
        rig_file = lab_rig(work) if rig_spec == "lab" else rig_spec
        config = load_rig(str(rig_file))
        bench = config.geometry.bench()
        t = config.geometry.limits["turntable"]
        limits = (t.low, t.high)
        started = time.monotonic()
        plans = build_photo_plans(
            c,
            bench,
            ks,
            rig=config.name,
            limits_deg=limits,
            loo_materials=args.loo_materials,
            predict_materials=args.predict_materials,
            corpus_meta={"corpus": str(c.path), "corpus_identity": c.identity},
            log=lambda line: print("  " + line, flush=True),
        )
        build_s = time.monotonic() - started
        print(f"rig {config.name}: plans in {build_s:.0f} s", flush=True)
        rig_out: dict = {"build_seconds": round(build_s, 1), "plans": {}}
        for k, plan in plans.items():
            plan.to_plan().save(work / f"{config.name}-photos-{k}.npz")
            runs = {"footprint-fit": (plan, "footprint-fit", {})}
            runs["pullpush"] = (plan, "pullpush", {})
            if k in extra:
                runs["footprint-fit, no footprint eq."] = (
                    plan,
                    "footprint-fit",
                    {"footprint_weight": 0.0},
                )
                runs["lincomb (no plan)"] = (plan, "lincomb", {})
                runs["footprint-fit, even angles"] = (
                    even_plan(plan, bench, c.grid, limits, 1.0),
                    "footprint-fit",
                    {},
                )
            entry: dict = {
                "arm_angles_deg": [float(a) for a in plan.angles_deg],
                "seen_bins": int(plan.seen().size),
                "predicted": {key: plan.meta["predicted"][key] for key, _ in METRICS},
                "runs": {},
            }
            print(
                f"\n== {config.name} photos-{k}: arm angles "
                + ", ".join(f"{a:g}" for a in plan.angles_deg)
                + f"; {entry['seen_bins']:,} bins seen; predicted (LOO over "
                f"{plan.meta['predicted']['materials']} corpus materials) cos median "
                f"{100 * plan.meta['predicted']['cosine_weighted_rms']['median']:.2f} %",
                flush=True,
            )
            header = f"  {'method':34s} {'material':26s}" + "".join(
                f"{label:>10s}" for _, label in METRICS
            )
            print(header)
            for label, (p, name, opts) in runs.items():
                per = {}
                for mname, tr in truth.items():
                    measured, counts = photo_ideal.ideal(
                        tr, p, noise=args.noise, rng=np.random.default_rng(0)
                    )
                    kw = dict(opts)
                    if name == "footprint-fit":
                        kw["counts"] = counts
                    if name == "lincomb":
                        kw["rng"] = np.random.default_rng(0)
                    t0 = time.monotonic()
                    est = reconstruct(
                        name,
                        measured,
                        plan=p.to_plan() if name == "footprint-fit" else None,
                        corpus=c,
                        **kw,
                    )
                    s = scores(est, tr, grazing)
                    s["seconds"] = round(time.monotonic() - t0, 1)
                    per[mname] = s
                    print(
                        f"  {label:34s} {mname:26s}"
                        + "".join(
                            f"{100 * s[key]:>9.2f}%" if key != "log_rmse" else f"{s[key]:>10.4f}"
                            for key, _ in METRICS
                        ),
                        flush=True,
                    )
                med = {key: float(np.median([per[m][key] for m in per])) for key, _ in METRICS}
                print(
                    f"  {label:34s} {'median of four':26s}"
                    + "".join(
                        f"{100 * med[key]:>9.2f}%" if key != "log_rmse" else f"{med[key]:>10.4f}"
                        for key, _ in METRICS
                    ),
                    flush=True,
                )
                entry["runs"][label] = {"per_material": per, "median": med}
            rig_out["plans"][k] = entry
            results["rigs"][config.name] = rig_out
            (work / "results.json").write_text(json.dumps(results, indent=1))
    print(f"\nresults: {work / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
