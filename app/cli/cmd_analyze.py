"""``brdflab analyze --corpus DIR --out DIR``: the CWB analysis and the plans it yields.

With ``--rig R --photos 3,20`` it writes photo plans instead (``photos-3.npz``, ``photos-20.npz``):
the arm angles a sphere rig photographs, chosen for the corpus by leave-one-material-out error
of the reconstruction from every bin those photos see (``core.planning``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from core.acquisition import arm_angles
from core.acquisition.binning import BinningOptions
from core.errors import ConfigError
from core.materials import corpus as corpora
from core.metrics import OBJECTIVES
from core.planning import select as photo_select
from core.planning.build import STEP_DEG, build_photo_plans
from core.planning.photo_plan import check_photo_counts
from core.reconstruction import cwb_solve, lincomb
from core.reconstruction.cwb import DOMAINS, analyze, residual_mean
from devices.config import load_rig

from ..scan_estimate import MIN_SAMPLES


def register(sub):
    p = sub.add_parser(
        "analyze",
        help="CWB analysis of a corpus; writes the cwb and lincomb-800 plans",
        description="Wavelet analysis of a corpus (Matusik et al. 2003, section 5) and the "
        "sampling plans derived from it: cwb (one bin per CWB coefficient) and lincomb-N "
        "(N constraints for the linear combination of corpus BRDFs).",
    )
    p.add_argument("--corpus", required=True, metavar="DIR", help="corpus folder (corpus build)")
    p.add_argument("--out", required=True, metavar="DIR", help="plan folder to write into")
    p.add_argument("--precision", type=float, default=0.03, help="per-BRDF precision (0.03)")
    p.add_argument("--domain", choices=DOMAINS, default="linear", help="analysis domain")
    p.add_argument(
        "--cwb-outside",
        choices=("prior", "zero"),
        default="prior",
        help="what the cwb solve assumes outside the CWB: the corpus's mean residual "
        "(default; ~10 s more for 96 materials) or 0 (the paper)",
    )
    p.add_argument("--lincomb-n", type=int, default=800, help="lincomb constraints (800)")
    p.add_argument(
        "--lincomb-model",
        choices=lincomb.MODELS,
        default="tables-squared",
        help="lincomb model: tables-squared (each channel from all corpus tables and their "
        "squares; default, best from ~400 samples up), tables (the tables alone; best below) "
        "or materials (the paper's one coefficient per material)",
    )
    p.add_argument(
        "--lincomb-objective",
        choices=OBJECTIVES,
        default="relative",
        help="the error the lincomb plan minimises: relative (RMS of f, the paper's; default) or "
        "cosine (RMS of f·cos θi·cos θo, by the light each bin reflects)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the lincomb selection")
    p.add_argument(
        "--rig",
        metavar="RIG",
        help="make the plans for this rig ('sim' or a rig file): bins its nominal geometry "
        "gives at least --min-samples samples, within the grazing limit. The CWB plan then "
        "reconstructs those bins (no value elsewhere); the lincomb plan draws its rows there "
        "and still fills the whole table",
    )
    p.add_argument(
        "--min-samples",
        type=int,
        default=None,
        help=f"with --rig: samples a bin needs (bin plans: {MIN_SAMPLES}; photo plans: 1, "
        "every bin a pixel falls in, weighted by its count)",
    )
    p.add_argument(
        "--photos",
        metavar="K[,K...]",
        help="with --rig: write photo plans photos-K.npz (K arm angles each, chosen for the "
        "corpus) instead of the bin plans",
    )
    p.add_argument(
        "--photo-step",
        type=float,
        default=STEP_DEG,
        metavar="DEG",
        help=f"photo plans: spacing of the candidate arm angles ({STEP_DEG:g}°)",
    )
    p.add_argument(
        "--loo-materials",
        type=int,
        default=photo_select.LOO_MATERIALS,
        metavar="N",
        help="photo plans: corpus materials each selection score leaves out in turn "
        f"({photo_select.LOO_MATERIALS}; 0: all)",
    )
    p.add_argument(
        "--exchange-passes",
        type=int,
        default=1,
        metavar="N",
        help="photo plans: exchange passes after the greedy choice (1; 0: greedy only)",
    )
    p.add_argument(
        "--predict-materials",
        type=int,
        default=0,
        metavar="N",
        help="photo plans: corpus materials the predicted error averages over (0: all)",
    )
    p.add_argument(
        "--min-cos",
        type=float,
        default=None,
        metavar="C",
        help="photo plans: the grazing limit, least cos θi and cos θo of a pixel the scan "
        "bins; recorded in the plan, which the scan and evaluate then bin by (default: "
        f"{GRAZING_MANY:g} for plans of {MANY_PHOTOS} photos or more, "
        f"{BinningOptions.min_cos:g} for fewer; docs/photo-plans.md)",
    )
    p.set_defaults(func=run)
    return p


#: The default grazing limit of plans with at least :data:`MANY_PHOTOS` photos: cos 0.1 (84°).
#: Their photos then reach the grazing peak where the metals keep their cosine-weighted
#: energy; measured on the paper's four from photos-20, the median went from 9.11 to 7.06 %.
#: With fewer photos the selection spends one on that strip, and photos-3's predicted error
#: rose from 14.4 to 17.0 % (docs/photo-plans.md), so those keep the binning's default.
GRAZING_MANY = 0.1
MANY_PHOTOS = 10


def grazing_limit(k: int, given: float | None) -> float:
    """The photo plan's ``min_cos``: the one given, else by its number of photos."""
    if given is not None:
        return given
    return GRAZING_MANY if k >= MANY_PHOTOS else BinningOptions.min_cos


def run(args, out) -> dict:
    if args.photos is not None:
        return run_photos(args, out)
    if args.min_samples is None:  # a bin plan's reach: what the scan plans for
        args.min_samples = MIN_SAMPLES
    c = corpora.load(args.corpus)
    if args.lincomb_n < 0:
        raise ConfigError(
            f"--lincomb-n is a number of rows ≥ 0 (0: no lincomb plan), not {args.lincomb_n}"
        )
    if args.lincomb_n > 0:  # before anything is written
        lincomb.check_plan_size(c, args.lincomb_n, model=args.lincomb_model)
    dest = Path(args.out)
    if dest.exists() and not dest.is_dir():
        raise ConfigError(f"--out {dest} exists and is not a folder")
    reach = None
    ident = {
        "corpus": str(Path(c.path).resolve()),
        "corpus_identity": c.identity,
        "materials": len(c),
    }
    if args.rig:
        if args.min_samples < 1:
            raise ConfigError(f"--min-samples must be at least 1, not {args.min_samples}")
        config = load_rig(args.rig)
        t = time.monotonic()
        turntable = config.geometry.limits["turntable"]  # the scan plans within these too
        reach = arm_angles.reach(
            config.geometry.bench(),
            c.grid,
            min_samples=args.min_samples,
            limits_deg=(turntable.low, turntable.high),
            progress=lambda done, total: out.progress(done, total, "rig reach", started=t),
        )
        valid = int(np.count_nonzero(c.grid.valid))
        out.say(
            f"rig {config.name}: {int(reach.sum()):,} of {valid:,} valid bins in reach "
            f"(≥ {args.min_samples} samples, within the grazing limit)"
        )
        if not reach.any():
            raise ConfigError(f"rig {config.name} reaches no bin of the {c.grid} grid")
        if 0 < (rows := 3 * int(reach.sum())) < args.lincomb_n:
            raise ConfigError(
                f"--lincomb-n {args.lincomb_n}: rig {config.name} reaches {rows:,} rows"
            )
        ident.update(rig=config.name, reach_bins=int(reach.sum()))
    dest.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()

    def progress(done: int, name: str) -> None:
        out.progress(done, len(c), "CWB analysis", started=started)

    def materials():
        # With a rig, the analysis sees the tables as 0 beyond its reach (what it measures).
        for i, name in enumerate(c.names):
            yield name, c.values[i] if reach is None else np.where(reach, c.values[i], 0.0)

    cwb = analyze(
        materials(), c.grid, precision=args.precision, domain=args.domain, progress=progress
    )
    t_analysis = time.monotonic() - started
    prior = residual_mean(materials(), cwb) if args.cwb_outside == "prior" else None
    plan = cwb_solve.build_plan(cwb, name="cwb", meta=ident, prior=prior, measurable=reach)
    cwb_path = plan.save(dest / "cwb.npz")
    out.say(
        f"cwb: {plan.meta['cwb_size']:,} coefficients (median {np.median(cwb.counts):,.0f} per "
        f"BRDF and channel), {plan.bins.size:,} bins to measure -> {cwb_path}"
    )
    out.say("  per level: " + ", ".join(f"{k}: {v:,}" for k, v in cwb.level_sizes().items()))
    result = {
        "corpus": str(c.path),
        "materials": len(c),
        "analysis_seconds": round(t_analysis, 1),
        "cwb": {**plan.summary(), "file": str(cwb_path)},
    }
    if args.lincomb_n > 0:
        name = f"lincomb-{args.lincomb_n}"
        lc = lincomb.build_plan(
            c,
            args.lincomb_n,
            model=args.lincomb_model,
            objective=args.lincomb_objective,
            reach=reach,
            rng=np.random.default_rng(args.seed),
            name=name,
        )
        lc_path = lc.save(dest / f"{name}.npz")
        out.say(
            f"{name}: {lc.n_samples} samples, {args.lincomb_model} model, "
            f"{args.lincomb_objective} objective -> {lc_path}"
        )
        result["lincomb"] = {**lc.summary(), "file": str(lc_path)}
    return result


def run_photos(args, out) -> dict:
    """``--photos``: one photo plan per K for the rig."""
    ks = check_photo_counts(args.photos)
    if not args.rig:
        raise ConfigError("--photos needs --rig sim|RIG.toml (the rig the photos are taken on)")
    min_samples = 1 if args.min_samples is None else args.min_samples
    if min_samples < 1:
        raise ConfigError(f"--min-samples must be at least 1, not {min_samples}")
    if not args.photo_step > 0:
        raise ConfigError(
            f"--photo-step must be a positive number of degrees, not {args.photo_step}"
        )
    if args.min_cos is not None and not (0.0 < args.min_cos < 1.0):
        raise ConfigError(f"--min-cos is a cosine between 0 and 1, not {args.min_cos:g}")
    for name in ("loo_materials", "exchange_passes", "predict_materials"):
        if getattr(args, name) < 0:
            flag = "--" + name.replace("_", "-")
            raise ConfigError(f"{flag} must be ≥ 0, not {getattr(args, name)}")
    c = corpora.load(args.corpus)
    dest = Path(args.out)
    if dest.exists() and not dest.is_dir():
        raise ConfigError(f"--out {dest} exists and is not a folder")
    config = load_rig(args.rig)
    turntable = config.geometry.limits["turntable"]
    started = time.monotonic()
    plans = {}
    limits = sorted({grazing_limit(k, args.min_cos) for k in ks}, reverse=True)
    for min_cos in limits:  # one selection per grazing limit
        group = [k for k in ks if grazing_limit(k, args.min_cos) == min_cos]
        if len(limits) > 1:
            out.say(f"photos {','.join(map(str, group))}: grazing limit cos {min_cos:g}")
        plans |= build_photo_plans(
            c,
            config.geometry.bench(),
            group,
            rig=config.name,
            limits_deg=(turntable.low, turntable.high),
            step_deg=args.photo_step,
            binning=BinningOptions(min_cos=min_cos),
            cfa=config.bayer(),
            loo_materials=args.loo_materials or None,
            exchange_passes=args.exchange_passes,
            predict_materials=args.predict_materials or None,
            min_samples=min_samples,
            corpus_meta={
                "corpus": str(Path(c.path).resolve()),
                "corpus_identity": c.identity,
                "materials": len(c),
            },
            progress=lambda done, total, what: out.progress(done, total, what, started=started),
            log=out.say,
        )
    dest.mkdir(parents=True, exist_ok=True)
    written = {}
    for plan in plans.values():
        path = plan.to_plan().save(dest / f"{plan.name}.npz")
        out.say(f"  -> {path}")
        pred = plan.meta["predicted"]
        written[plan.name] = {
            "file": str(path),
            "arm_angles_deg": [float(a) for a in plan.angles_deg],
            "seen_bins": int(plan.seen().size),
            "predicted": {k: v for k, v in pred.items() if k != "per_material"},
        }
    return {
        "corpus": str(c.path),
        "materials": len(c),
        "rig": config.name,
        "seconds": round(time.monotonic() - started, 1),
        "photo_plans": written,
    }
