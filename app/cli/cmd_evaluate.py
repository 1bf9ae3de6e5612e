"""``brdflab evaluate``: sample a known BRDF at a plan, reconstruct it, score the result."""

from __future__ import annotations

import time

import numpy as np

from core import merl, metrics, plans
from core.reconstruction.reconstruct import METHODS, load_methods, reconstruct, sample

from .. import missing_bins
from . import corpus_arg


def register(sub):
    load_methods()
    p = sub.add_parser(
        "evaluate",
        help="sample a known BRDF at a plan, reconstruct, score",
        description="Sample a known BRDF at a plan's bins (optionally with noise), reconstruct "
        "it with a method, and report the error metrics against the truth.",
    )
    p.add_argument("--truth", required=True, metavar="F", help="MERL .binary file of the truth")
    p.add_argument("--plan", required=True, help="plan name or .npz path")
    p.add_argument("--method", required=True, choices=sorted(METHODS), help="reconstruction")
    p.add_argument("--corpus", metavar="DIR", help="corpus folder (lincomb, pca)")
    p.add_argument("--noise", type=float, default=0.0, help="relative noise, e.g. 0.02")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise")
    p.add_argument("--plans", metavar="DIR", help="plan folder")
    p.add_argument("--out", metavar="F", help="write the reconstruction as MERL .binary")
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    truth = merl.load(args.truth)
    plan = plans.resolve_plan(args.plan, folder=args.plans, dense_grid=truth.grid)
    c = corpus_arg.load_for(args.method, args.corpus, plan)
    measured = sample(truth, plan, noise=args.noise, rng=np.random.default_rng(args.seed))
    started = time.perf_counter()
    estimate = reconstruct(args.method, measured, plan=plan, corpus=c)
    seconds = time.perf_counter() - started
    scores = metrics.compare(estimate, truth)
    if args.out:
        merl.save(estimate, args.out)
    out.say(
        f"{truth.name}: {args.method} from {plan.n_samples:,} samples of plan {plan.name}"
        f" (noise {100 * args.noise:g} %) in {seconds:.2f} s"
    )
    out.say(f"  relative RMS        {100 * scores['relative_rms']:.3f} %")
    out.say(f"  cos-weighted RMS    {100 * scores['cosine_weighted_rms']:.3f} %")
    out.say(f"  log RMSE            {scores['log_rmse']:.5f}")
    if note := missing_bins.note(estimate, "have no value in the truth"):
        out.say(f"  note: {note}")
    return {
        "truth": args.truth,
        "plan": plan.name,
        "method": args.method,
        "samples": plan.n_samples,
        "noise": args.noise,
        "seconds": round(seconds, 3),
        "out": args.out,
        **missing_bins.counts(estimate),
        **scores,
    }
