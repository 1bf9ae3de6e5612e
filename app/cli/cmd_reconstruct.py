"""``brdflab reconstruct SESSION --method M --out F.binary``: a full table from a session's bins.

The measured table is :func:`core.acquisition.session.measured_table` (per-bin trimmed means); the
plan is the session's own copy unless ``--plan`` names another one on the same grid (a method such
as ``cwb`` needs its plan's data, so a dense scan can be reconstructed the CWB way). The result goes
to ``--out`` and, with its provenance, into the session's ``reconstructions/`` folder
(:func:`app.session_reconstruction.reconstruct_session`, which the GUI calls too).
"""

from __future__ import annotations

from core import plans
from core.acquisition.session import Session
from core.atomic import atomic_write
from core.reconstruction.reconstruct import METHODS, load_methods

from .. import missing_bins
from ..session_reconstruction import reconstruct_session
from . import corpus_arg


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
        help="reconstruction (default: the plan's method, e.g. footprint-fit for a photo plan; "
        "pullpush for a plan made for none)",
    )
    p.add_argument("--corpus", metavar="DIR", help="corpus folder (lincomb, pca, footprint-fit)")
    p.add_argument("--plan", help="another plan on the session's grid (default the session's)")
    p.add_argument("--plans", metavar="DIR", help="plan folder for --plan")
    p.add_argument("--out", required=True, metavar="F", help="MERL .binary file to write")
    p.set_defaults(func=run)
    return p


def default_method(plan: plans.Plan) -> str:
    """The method a plan was made for (``cwb``, ``lincomb``, ...), else pull-push, which
    reconstructs from any bins (a dense or quick plan)."""
    return plan.method if plan.method in METHODS else "pullpush"


def run(args, out) -> dict:
    session = Session.open(args.session)
    plan = (
        session.plan
        if args.plan is None
        else plans.resolve_plan(args.plan, folder=args.plans, dense_grid=session.grid)
    )
    method = args.method or default_method(plan)
    c = corpus_arg.load_for(method, args.corpus, plan)
    made = reconstruct_session(session, method, plan=plan, corpus=c)
    written = atomic_write(args.out, made.data)
    if session.state != "finished":
        out.say(f"note: the session is {session.state}; this uses the bins measured so far")
    out.say(
        f"{made.result.name}: {method} from {made.measured_bins:,} measured bins "
        f"(plan {plan.name}) in {made.seconds:.2f} s -> {written}"
    )
    if note := missing_bins.note(made.result):
        out.say(f"  note: {note}")
    out.say(f"  also kept as {made.kept}")
    return {
        "session": str(session.folder),
        "state": session.state,
        "method": method,
        "plan": plan.name,
        "measured_bins": made.measured_bins,
        "seconds": round(made.seconds, 3),
        "out": str(written),
        "kept": str(made.kept),
        "grid": list(session.grid.shape),
        **missing_bins.counts(made.result),
    }
