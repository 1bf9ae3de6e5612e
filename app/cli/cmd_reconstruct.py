"""``brdflab reconstruct SESSION --method M --out F.binary``: a full table from a session's bins.

The measured table is :func:`core.acquisition.session.measured_table` (per-bin trimmed means); the
plan is the session's own copy unless ``--plan`` names another one on the same grid (a method such
as ``cwb`` needs its plan's data, so a dense scan can be reconstructed the CWB way). The result goes
to ``--out`` and into the session's ``reconstructions/`` folder.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np

from core import merl
from core.acquisition.session import Session, measured_table
from core.atomic import atomic_write
from core.errors import ConfigError
from core.output import export
from core.reconstruction.reconstruct import METHODS, load_methods, reconstruct

from ..scan_runner import resolve_plan
from . import corpus_arg, missing_bins


def register(sub):
    load_methods()
    p = sub.add_parser(
        "reconstruct",
        help="reconstruct a full BRDF from a session's measured bins",
        description="Reconstruct a full table from the bins a scan measured, write it as a "
        "MERL .binary file and into the session's reconstructions/ folder.",
    )
    p.add_argument("session", metavar="SESSION", help="session folder")
    p.add_argument(
        "--method",
        choices=sorted(METHODS),
        help="reconstruction (default: the plan's method, e.g. footprint-fit for a photo plan)",
    )
    p.add_argument("--corpus", metavar="DIR", help="corpus folder (lincomb, pca, footprint-fit)")
    p.add_argument("--plan", help="another plan on the session's grid (default the session's)")
    p.add_argument("--plans", metavar="DIR", help="plan folder for --plan")
    p.add_argument("--out", required=True, metavar="F", help="MERL .binary file to write")
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    session = Session.open(args.session)
    plan = (
        session.plan
        if args.plan is None
        else resolve_plan(args.plan, folder=args.plans, dense_grid=session.grid)
    )
    if plan.grid != session.grid:
        raise ConfigError(
            f"plan {plan.name} is on a {plan.grid} grid, the session on {session.grid}"
        )
    measured = measured_table(session)
    n_bins = int(np.sum(np.any(np.isfinite(measured.values), axis=0)))
    if n_bins == 0:
        raise ConfigError(f"{session.folder}: no measured bins yet (scan first)")
    if args.method is None:
        if plan.method not in METHODS:
            raise ConfigError(
                f"plan {plan.name} is a {plan.method} plan, no reconstruction method of that "
                f"name: give --method ({', '.join(sorted(METHODS))})"
            )
        args.method = plan.method
    c = corpus_arg.load_for(args.method, args.corpus, plan)
    options = {}
    if args.method == "footprint-fit":  # it weights each bin by its samples
        options["counts"] = np.bincount(session.all_samples().bins, minlength=session.grid.size)
    started = time.perf_counter()
    estimate = reconstruct(args.method, measured, plan=plan, corpus=c, **options)
    seconds = time.perf_counter() - started
    data = merl.encode(estimate)  # one encoding for both files and the hash
    written = atomic_write(args.out, data)
    kept = atomic_write(session.reconstruction_path(args.method), data)
    # What made it, beside it: export's report names the plan and corpus actually used.
    made = {
        "method": args.method,
        "plan": f"{plan.name} ({plan.method}), {np.unique(plan.bins).size:,} bins",
        "corpus": str(Path(c.path).resolve()) if c is not None else None,
        "corpus_identity": c.identity if c is not None else None,
        "measured_bins": n_bins,
        "session_state": session.state,
        "negatives_clipped": estimate.meta.get("negatives_clipped", 0),
        **missing_bins.counts(estimate),
        "when": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "sha256": hashlib.sha256(data).hexdigest(),  # a later file of that name is not this one
    }
    atomic_write(export.provenance_path(kept), (json.dumps(made, indent=1) + "\n").encode())
    if session.state != "finished":
        out.say(f"note: the session is {session.state}; this uses the bins measured so far")
    out.say(
        f"{measured.name}: {args.method} from {n_bins:,} measured bins (plan {plan.name}) "
        f"in {seconds:.2f} s -> {written}"
    )
    if note := missing_bins.note(estimate):
        out.say(note)
    out.say(f"  also kept as {kept}")
    return {
        "session": str(session.folder),
        "state": session.state,
        "method": args.method,
        "plan": plan.name,
        "measured_bins": n_bins,
        "seconds": round(seconds, 3),
        "out": str(written),
        "kept": str(kept),
        "grid": list(session.grid.shape),
        **missing_bins.counts(estimate),
    }
