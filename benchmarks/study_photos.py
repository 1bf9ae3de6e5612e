"""Error against the number of photos: photo plans on ``--rig sim`` at MERL resolution, ideal
and measured, for the paper's four materials and several reconstruction methods.

For each K in ``--photos`` it takes ``photos-K.npz`` from ``--plans`` (``brdflab analyze --rig
sim --photos ...``; missing ones are built here with make measure's quicker selection
settings), then for each of the paper's four materials (held out of the corpus):

- **ideal**: the truth sampled as the plan's photos see it on the rig
  (:func:`core.planning.ideal.ideal` with :func:`core.acquisition.pixel_view.what_pixels_see`:
  each colour at its photosites' positions, near the peak what each pixel's area integrates),
  with the noise of a trimmed mean of each bin's samples;
- **measured**: when ``--sessions`` holds ``s-sim-K-<material>`` (made by
  ``benchmarks/study_photos_measured.py``), that session's measured table with its own view of
  the pixels;

reconstructed with each method of ``--methods``: ``footprint-fit`` (the plan's method),
``pullpush`` (no corpus), ``lincomb`` (every measured bin a row, no plan) and ``pca``, and scored
in the cosine-weighted RMS (what a renderer sees), the relative RMS below the grazing limit, the
relative RMS over the bins the rig resolves (at or above the footprint, below the grazing
limit), the whole-table relative RMS and the log RMSE. It prints a table per K and the medians
over the four, writes ``results.json``, and lit spheres of truth and reconstruction side by side
(``--spheres``: PNGs of footprint-fit's ideal and measured at each K).

Run (an hour or more for every K and method; run it in the background)::

    nohup .venv/bin/python benchmarks/study_photos.py --plans P --corpus C \\
        [--sessions DIR] [--photos 1,2,3,5,10,20,50] [--methods footprint-fit,pullpush,...] \\
        --out DIR > study.log 2>&1 &

Numbers: ``docs/photo-plans.md`` ("Error against the number of photos").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from core import metrics, plans  # noqa: E402
from core.acquisition.binning import BinningOptions  # noqa: E402
from core.acquisition.pixel_view import what_pixels_see  # noqa: E402
from core.acquisition.session import Session, measured_table  # noqa: E402
from core.brdf import TabulatedBrdf  # noqa: E402
from core.materials import corpus as corpora  # noqa: E402
from core.materials import nbrdf  # noqa: E402
from core.materials.corpus import PAPER_TEST_MATERIALS, SHARED_NBRDF_ZIP  # noqa: E402
from core.output import preview  # noqa: E402
from core.planning import ideal as photo_ideal  # noqa: E402
from core.planning.build import build_photo_plans  # noqa: E402
from core.planning.photo_plan import PhotoPlan  # noqa: E402
from core.reconstruction.footprint_fit import footprint_bins  # noqa: E402
from core.reconstruction.reconstruct import reconstruct  # noqa: E402
from devices.config import load_rig  # noqa: E402

METRICS = (
    ("cosine_weighted_rms", "cos"),
    ("relative_rms_below_grazing", "rel<graz"),
    ("relative_rms_resolved", "rel resolved"),
    ("relative_rms", "rel"),
    ("log_rmse", "log"),
)
METHODS = "footprint-fit,pullpush,lincomb,pca"


def truths(grid) -> dict[str, TabulatedBrdf]:
    out = {}
    for net in nbrdf.iter_networks(SHARED_NBRDF_ZIP, PAPER_TEST_MATERIALS):
        values = np.empty((3, *grid.shape))
        nbrdf.decode_values(net, grid, out=values, invalid=np.nan)
        out[net.name] = TabulatedBrdf(values, name=net.name)
    return out


def scores(estimate, truth, grazing: float, n_fp: int) -> dict[str, float]:
    s = metrics.compare(estimate, truth)
    below = truth.grid.theta_d_below(grazing)[None, :, None]
    cut = np.where(below, truth.values, np.nan)
    s["relative_rms_below_grazing"] = float(metrics.relative_rms(estimate, cut))
    resolved = below & (np.arange(truth.grid.n_th) >= n_fp)[:, None, None]
    cut = np.where(resolved, truth.values, np.nan)
    s["relative_rms_resolved"] = float(metrics.relative_rms(estimate, cut))
    return {k: float(s[k]) for k, _ in METRICS}


def method_options(name: str, counts, seen: dict, plan: PhotoPlan) -> dict:
    """The keywords each method takes from a photo plan's measurement."""
    if name == "footprint-fit":
        return {"plan": plan.to_plan(), "counts": counts, **seen}
    if name == "pullpush":
        return {"counts": counts}
    if name == "lincomb":
        return {"rng": np.random.default_rng(0)}
    return {}


def load_plans(args, c, config, ks) -> dict[int, PhotoPlan]:
    out, missing = {}, []
    for k in ks:
        path = Path(args.plans) / f"photos-{k}.npz"
        if path.is_file():
            out[k] = PhotoPlan.from_plan(plans.load(path))
        else:
            missing.append(k)
    if missing:
        t = config.geometry.limits["turntable"]
        print(f"building photos-{','.join(map(str, missing))} (quick settings)", flush=True)
        built = build_photo_plans(
            c,
            config.geometry.bench(),
            missing,
            rig=config.name,
            limits_deg=(t.low, t.high),
            cfa=config.bayer(),
            loo_materials=8,
            exchange_passes=0,
            predict_materials=16,
            corpus_meta={"corpus": str(c.path), "corpus_identity": c.identity},
            log=lambda line: print("  " + line, flush=True),
        )
        Path(args.plans).mkdir(parents=True, exist_ok=True)
        for k, p in built.items():
            p.to_plan().save(Path(args.plans) / f"photos-{k}.npz")
            out[k] = p
    return out


def fmt(s: dict) -> str:
    return "".join(
        f"{100 * s[key]:>13.2f}%" if key != "log_rmse" else f"{s[key]:>14.4f}" for key, _ in METRICS
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plans", required=True, help="folder of photos-K.npz (missing K built)")
    ap.add_argument("--corpus", required=True, help="the corpus (the paper's four held out)")
    ap.add_argument("--rig", default="sim")
    ap.add_argument("--sessions", help="folder of s-<rig>-K-<material> sessions (measured)")
    ap.add_argument("--photos", default="1,2,3,5,10,20,50")
    ap.add_argument("--methods", default=METHODS)
    ap.add_argument(
        "--all-methods-at",
        default="",
        help="K at which every method runs (others: footprint-fit and pullpush); default all",
    )
    ap.add_argument("--noise", type=float, default=photo_ideal.DEFAULT_NOISE)
    ap.add_argument("--spheres", default="3,20", help="K for the lit-sphere PNGs")
    ap.add_argument("--out", required=True, help="folder for results.json and the spheres")
    args = ap.parse_args()
    ks = [int(k) for k in args.photos.split(",")]
    methods = args.methods.split(",")
    sphere_ks = {int(k) for k in args.spheres.split(",") if k}
    all_at = {int(k) for k in args.all_methods_at.split(",") if k}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    c = corpora.load(args.corpus)
    config = load_rig(args.rig)
    bench = config.geometry.bench()
    binning = BinningOptions()
    grazing = math.degrees(math.acos(binning.min_cos))
    truth = truths(c.grid)
    print(f"corpus {c.path}: {len(c)} materials; held out {', '.join(c.excluded)}", flush=True)
    photo_plans = load_plans(args, c, config, ks)
    results: dict = {"corpus": str(c.path), "rig": config.name, "noise": args.noise, "plans": {}}
    header = f"  {'K':>3s} {'method':14s} {'source':9s} {'material':26s}" + "".join(
        f"{label:>14s}" for _, label in METRICS
    )
    for k in ks:
        plan = photo_plans[k]
        n_fp = footprint_bins(c.grid, plan.footprint_theta_h())
        seen_ideal = what_pixels_see(
            bench, c.grid, plan.angles_deg, options=binning, cfa=config.bayer()
        )
        predicted = plan.meta.get("predicted", {}).get("cosine_weighted_rms", {})
        print(
            f"\n== photos-{k}: arm angles {', '.join(f'{a:g}' for a in plan.angles_deg)}; "
            f"predicted cos-weighted median {100 * predicted.get('median', math.nan):.2f} %"
        )
        print(header, flush=True)
        entry: dict = {"arm_angles_deg": [float(a) for a in plan.angles_deg], "runs": {}}
        sources: dict[str, dict] = {}
        for name, tr in truth.items():
            m, n = photo_ideal.ideal(
                tr, plan, noise=args.noise, rng=np.random.default_rng(0), **seen_ideal
            )
            sources.setdefault("ideal", {})[name] = (m, n, seen_ideal)
            folder = Path(args.sessions or "") / f"s-{config.name}-{k}-{name}"
            if args.sessions and (folder / "session.json").is_file():
                s = Session.open(folder)
                angles = [s.angles_deg[i] for i in sorted(s.finished())]
                seen = what_pixels_see(
                    s.bench, s.grid, angles, options=s.options, cfa=config.bayer()
                )
                counts = np.bincount(s.all_samples().bins, minlength=s.grid.size)
                sources.setdefault("measured", {})[name] = (measured_table(s), counts, seen)
        at_k = methods
        if all_at and k not in all_at:
            at_k = [m for m in methods if m in ("footprint-fit", "pullpush")]
        for method in at_k:
            for source, per_source in sources.items():
                per = {}
                for name, (m, n, seen) in per_source.items():
                    t0 = time.monotonic()
                    est = reconstruct(method, m, corpus=c, **method_options(method, n, seen, plan))
                    s = scores(est, truth[name], grazing, n_fp)
                    s["seconds"] = round(time.monotonic() - t0, 1)
                    per[name] = s
                    print(f"  {k:>3d} {method:14s} {source:9s} {name:26s}{fmt(s)}", flush=True)
                    if method == "footprint-fit" and k in sphere_ks:
                        pair = [preview.sphere(truth[name]), preview.sphere(est)]
                        img = np.concatenate(pair, axis=1)  # truth left, reconstruction right
                        exposure = preview.auto_exposure(pair[0])
                        preview.write_png(
                            out / f"sphere-{k}-{source}-{name}.png",
                            preview.to_srgb8(img, exposure=exposure, auto=False),
                        )
                med = {key: float(np.median([per[x][key] for x in per])) for key, _ in METRICS}
                print(f"  {k:>3d} {method:14s} {source:9s} {'median of four':26s}{fmt(med)}")
                entry["runs"][f"{method} {source}"] = {"per_material": per, "median": med}
        results["plans"][k] = entry
        (out / "results.json").write_text(json.dumps(results, indent=1))
    print(f"\nresults: {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
