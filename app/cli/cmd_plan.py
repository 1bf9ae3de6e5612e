"""``brdflab plan list | plan show NAME``: the sampling plans in the plan folder."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from core import plans
from core.errors import ConfigError, FormatError


def register(sub):
    p = sub.add_parser("plan", help="list sampling plans or show one")
    nested = p.add_subparsers(
        dest="plan_command", parser_class=type(p), metavar="SUBCOMMAND", required=True
    )
    ls = nested.add_parser("list", help="the plans in the plan folder")
    show = nested.add_parser("show", help="what a plan measures")
    show.add_argument("plan", help="plan name or .npz path")
    for q in (ls, show):
        q.add_argument(
            "--plans", metavar="DIR", help="plan folder (default $BRDFLAB_PLANS or user data)"
        )
        q.add_argument(
            "--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS
        )
    ls.set_defaults(func=run_list)
    show.set_defaults(func=run_show)
    p.set_defaults(func=run_list)
    return p


def run_list(args, out) -> dict:
    given = getattr(args, "plans", None)
    folder = plans.plan_folder(given)
    if given is not None and not folder.is_dir():
        raise ConfigError(
            f"--plans {folder}: " + ("not a folder" if folder.exists() else "no such folder")
        )
    found, unreadable = [], []
    for path in plans.list_plans(folder):
        try:
            p = plans.load(path)
        except FormatError as err:  # one broken file does not hide the others
            unreadable.append({"file": str(path), "error": str(err)})
            out.say(f"{path.stem:16s} unreadable: {err}")
            continue
        found.append({**p.summary(), "file": str(path)})
        out.say(f"{p.name:16s} {p.method:8s} {p.n_samples:>9,} samples  {path}")
    if not found and not unreadable:
        out.say(
            f"no plans in {folder} (make some with: brdflab analyze --corpus DIR --out {folder})"
        )
    return {"folder": str(folder), "plans": found, "unreadable": unreadable}


def run_show(args, out) -> dict:
    p = plans.resolve_plan(args.plan, folder=args.plans)
    try:
        path: Path | str = plans.resolve(args.plan, folder=args.plans)
    except ConfigError:  # resolve_plan built the dense plan
        path = "(built in: every valid bin of the MERL grid)"
    i_th, _, _ = p.grid.unravel(p.bins)
    th_edges = np.degrees(p.grid.theta_h_edges())
    per_th = np.bincount(i_th, minlength=p.grid.n_th)
    s = {**p.summary(), "file": str(path), "bins_per_theta_h": per_th.tolist()}
    out.say(f"{p.name}: {p.method} plan on {p.grid}, {s['bins']:,} bins, {p.n_samples:,} samples")
    for k, v in p.meta.items():
        if k not in ("level_sizes",) and not isinstance(v, list | dict):
            out.say(f"  {k:16s} {v}")
    dense_half = int(np.searchsorted(np.cumsum(per_th), per_th.sum() / 2))
    out.say(f"  half the bins have θh < {th_edges[dense_half + 1]:.1f}° (dense near the peak)")
    out.say("  arm angles: planned by the scan planner from a rig's geometry (brdflab scan)")
    return s
