"""``brdflab evaluate``: sample a known BRDF at a plan, reconstruct it, score the result.

A bin plan is sampled at its bins (``core.reconstruction.reconstruct.sample``). A photo plan
(``photos-K``) is sampled the way its photos measure (``core.planning.ideal``): the truth at every
bin they see, with the noise of a trimmed mean of that many samples of ``--noise`` each, and below
the camera's footprint one footprint mean per θd a mirror point lies at — the *ideal* of the plan,
which every measured figure can stand beside. ``--rig`` photographs the plan's arm angles on that
rig (its coverage and footprint) when it is not the one the plan was made for.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from core import merl, metrics, plans
from core.acquisition.binning import BinningOptions
from core.acquisition.pixel_view import what_pixels_see
from core.errors import ConfigError
from core.planning import ideal as photo_ideal
from core.planning.photo_plan import PhotoPlan, is_photo_plan, on_rig
from core.reconstruction.reconstruct import METHODS, load_methods, reconstruct, sample
from devices.config import is_simulated, load_rig

from .. import missing_bins
from . import corpus_arg


def register(sub):
    load_methods()
    p = sub.add_parser(
        "evaluate",
        help="sample a known BRDF at a plan, reconstruct, score",
        description="Sample a known BRDF at a plan's bins (a photo plan: at the bins its photos "
        "see, with their samples' noise; below the footprint, footprint means), reconstruct it "
        "with a method, and report the error metrics against the truth.",
    )
    p.add_argument("--truth", required=True, metavar="F", help="MERL .binary file of the truth")
    p.add_argument("--plan", required=True, help="plan name or .npz path")
    p.add_argument(
        "--method",
        choices=sorted(METHODS),
        help="reconstruction (default: the plan's method, e.g. footprint-fit for a photo plan)",
    )
    p.add_argument("--corpus", metavar="DIR", help="corpus folder (lincomb, pca, footprint-fit)")
    p.add_argument(
        "--rig",
        metavar="RIG",
        help="photo plans: the rig ('sim' or a rig file) that takes the plan's photos "
        "(default the one it was made for, as the plan records it)",
    )
    p.add_argument(
        "--noise",
        type=float,
        default=None,
        help="relative noise, e.g. 0.02: of each value (bin plans; default 0) or of each "
        f"sample (photo plans; default {photo_ideal.DEFAULT_NOISE:g})",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the noise")
    p.add_argument("--plans", metavar="DIR", help="plan folder")
    p.add_argument("--out", metavar="F", help="write the reconstruction as MERL .binary")
    p.set_defaults(func=run)
    return p


def _method(args, plan) -> str:
    if args.method:
        return args.method
    if plan.method in METHODS:
        return plan.method
    raise ConfigError(
        f"plan {plan.name} is a {plan.method} plan, no reconstruction method of that name: "
        f"give --method ({', '.join(sorted(METHODS))})"
    )


def run(args, out) -> dict:
    truth = merl.load(args.truth)
    plan = plans.resolve_plan(args.plan, folder=args.plans, dense_grid=truth.grid)
    if is_photo_plan(plan):
        return run_photos(args, out, truth, plan)
    if args.rig:
        raise ConfigError(f"--rig is for photo plans; {plan.name} is a {plan.method} plan")
    name = _method(args, plan)
    noise = 0.0 if args.noise is None else args.noise
    c = corpus_arg.load_for(name, args.corpus, plan)
    measured = sample(truth, plan, noise=noise, rng=np.random.default_rng(args.seed))
    started = time.perf_counter()
    estimate = reconstruct(name, measured, plan=plan, corpus=c)
    seconds = time.perf_counter() - started
    scores = metrics.compare(estimate, truth)
    if args.out:
        merl.save(estimate, args.out)
    out.say(
        f"{truth.name}: {name} from {plan.n_samples:,} samples of plan {plan.name}"
        f" (noise {100 * noise:g} %) in {seconds:.2f} s"
    )
    out.say(f"  relative RMS        {100 * scores['relative_rms']:.3f} %")
    out.say(f"  cos-weighted RMS    {100 * scores['cosine_weighted_rms']:.3f} %")
    out.say(f"  log RMSE            {scores['log_rmse']:.5f}")
    if note := missing_bins.note(estimate, "have no value in the truth"):
        out.say(f"  note: {note}")
    return {
        "truth": args.truth,
        "plan": plan.name,
        "method": name,
        "samples": plan.n_samples,
        "noise": noise,
        "seconds": round(seconds, 3),
        "out": args.out,
        **missing_bins.counts(estimate),
        **scores,
    }


def below_grazing(estimate, truth, grazing_deg: float) -> float:
    """Relative RMS over the bins whose θd range ends at or below the grazing limit."""
    keep = truth.grid.theta_d_below(grazing_deg)[None, :, None]
    cut = dataclasses.replace(truth, values=np.where(keep, truth.values, np.nan))
    return float(metrics.relative_rms(estimate, cut))


def run_photos(args, out, truth, plan) -> dict:
    """The ideal of a photo plan: sample as its photos would, reconstruct, score."""
    if plan.grid != truth.grid:
        raise ConfigError(f"plan {plan.name} is on a {plan.grid} grid, the truth on {truth.grid}")
    photos = PhotoPlan.from_plan(plan)
    binning = BinningOptions.of_plan(plan)
    config = None
    if args.rig:
        config = load_rig(args.rig)
        turntable = config.geometry.limits["turntable"]
        photos = on_rig(
            photos,
            config.geometry.bench(),
            rig=config.name,
            limits_deg=(turntable.low, turntable.high),
            options=binning,
        )
    elif is_simulated(str(photos.meta.get("rig"))):  # a shipped rig: its bench is known
        config = load_rig(photos.meta["rig"])
    # What each photo's pixels see of their bins, when the rig is known.
    pixels: dict = {}
    if config is not None:
        seen_by = config.binning(plan)  # as the rig's scan of the plan bins
        bench = config.geometry.bench()
        pixels = what_pixels_see(bench, truth.grid, photos.angles_deg, options=seen_by)
    name = _method(args, plan)
    noise = photo_ideal.DEFAULT_NOISE if args.noise is None else args.noise
    c = corpus_arg.load_for(name, args.corpus, plan)
    measured, counts = photo_ideal.ideal(
        truth, photos, noise=noise, rng=np.random.default_rng(args.seed), **pixels
    )
    used = photos.to_plan()
    options = {"counts": counts, **pixels} if name == "footprint-fit" else {}
    started = time.perf_counter()
    estimate = reconstruct(name, measured, plan=used, corpus=c, **options)
    seconds = time.perf_counter() - started
    scores = metrics.compare(estimate, truth)
    grazing = float(photos.meta.get("grazing_deg", math.degrees(math.acos(binning.min_cos))))
    scores["relative_rms_below_grazing"] = below_grazing(estimate, truth, grazing)
    if args.out:
        merl.save(estimate, args.out)
    seen = int(np.count_nonzero(np.any(np.isfinite(measured.values), axis=0)))
    rig = photos.meta.get("rig", "?")
    out.say(
        f"{truth.name}: {name} from the ideal of {plan.name} ({photos.k} photos on rig {rig}: "
        f"{seen:,} bins, footprint θh < {photos.meta.get('footprint_theta_h_deg', 0):.3f}°; "
        f"noise {100 * noise:g} % per sample) in {seconds:.2f} s"
    )
    out.say(f"  cos-weighted RMS    {100 * scores['cosine_weighted_rms']:.3f} %")
    out.say(f"  relative RMS        {100 * scores['relative_rms']:.3f} %")
    out.say(
        f"  relative RMS θd ≤ {grazing:.1f}°  {100 * scores['relative_rms_below_grazing']:.3f} %"
    )
    out.say(f"  log RMSE            {scores['log_rmse']:.5f}")
    return {
        "truth": args.truth,
        "plan": plan.name,
        "method": name,
        "rig": rig,
        "photos": photos.k,
        "arm_angles_deg": [float(a) for a in photos.angles_deg],
        "measured_bins": seen,
        "noise": noise,
        "noise_model": "per-sample relative noise / sqrt(count) (x1.1 from 4 samples, the trim); "
        "footprint means: / sqrt(photos at that θd)",
        "seconds": round(seconds, 3),
        "out": args.out,
        "grazing_deg": grazing,
        "pixel_positions": bool(pixels),
        **scores,
    }
