"""``brdflab plan list | plan show NAME``: the sampling plans in the plan folder."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from core import plans
from core.errors import ConfigError, FormatError
from core.planning.photo_plan import PhotoPlan, is_photo_plan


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
        if is_photo_plan(p):
            cw = p.meta.get("predicted", {}).get("cosine_weighted_rms", {}).get("median")
            pred = f", predicted {100 * cw:.2f} % cos-weighted" if cw is not None else ""
            out.say(
                f"{p.name:16s} {p.method:8s} {p.meta.get('photos', '?'):>4} photos on rig "
                f"{p.meta.get('rig', '?')}{pred}  {path}"
            )
            continue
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
    if is_photo_plan(p):
        return show_photos(p, path, out)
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


def _pct(v) -> str:
    return f"{100 * v:.2f} %" if isinstance(v, int | float) else "?"


def show_photos(plan, path, out) -> dict:
    """``plan show`` of a photo plan: its rig, arm angles, what each photo sees, its prediction."""
    try:
        pp = PhotoPlan.from_plan(plan)
    except FormatError as err:
        raise FormatError(f"{path}: {err}") from None
    m = plan.meta
    s = {
        **plan.summary(),
        "file": str(path),
        "arm_angles_deg": [float(a) for a in pp.angles_deg],
        **pp.summary(),
    }
    out.say(
        f"{plan.name}: photo plan of {pp.k} arm angles for rig {m.get('rig', '?')}, "
        f"reconstructed with {plan.method}, on {plan.grid}"
    )
    out.say("  arm angles (°): " + ", ".join(f"{a:g}" for a in pp.angles_deg))
    out.say(
        f"  footprint: θh < {m.get('footprint_theta_h_deg', 0):.3f}° "
        f"({m.get('footprint_bins', '?')} θh bins; sphere {m.get('sphere_px', '?')} binned px "
        f"across) — those bins are footprint means, one per θd a mirror point lies at"
    )
    out.say(
        f"  sees {s['seen_bins']:,} bins (≥ {m.get('min_samples', 1)} samples) of "
        f"{int(plan.grid.valid.sum()):,} valid; grazing limit θd ≤ {m.get('grazing_deg', '?')}°"
    )
    out.say(f"  {'arm °':>8} {'bins':>8} {'samples':>9}  {'θd range':>13}  footprint θd")
    for ph in s["photos"]:
        lo, hi = ph["theta_d_deg"]
        rng = f"{lo:g}–{hi:g}°" if lo is not None else "-"
        fp = ph["footprint_theta_d"]
        fps = f"bin {fp}" if fp >= 0 else "not seen"
        out.say(
            f"  {ph['arm_angle_deg']:>8g} {ph['bins']:>8,} {ph['samples']:>9,}  {rng:>13}  {fps}"
        )
    sel = m.get("selection", {})
    if sel:
        out.say(
            f"  chosen by {sel.get('how', '?')} over {sel.get('candidates', '?')} candidates "
            f"{sel.get('step_deg', '?')}° apart, scored on {sel.get('loo_materials', '?')} "
            f"materials left out in turn (score {_pct(sel.get('score_value'))})"
        )
    pred = m.get("predicted", {})
    if pred:
        out.say(
            f"  predicted error (each of {pred.get('materials', '?')} corpus materials fitted "
            f"from the others, ideal noiseless photos): median / mean / max"
        )
        for key, label in (
            ("cosine_weighted_rms", "cos-weighted RMS"),
            ("relative_rms_below_grazing", "relative RMS θd ≤ grazing"),
            ("relative_rms", "relative RMS"),
        ):
            v = pred.get(key, {})
            out.say(
                f"    {label:26s} {_pct(v.get('median'))} / {_pct(v.get('mean'))} / "
                f"{_pct(v.get('max'))}"
            )
        v = pred.get("log_rmse", {})
        if v:
            out.say(
                f"    {'log RMSE':26s} {v.get('median', 0):.5f} / {v.get('mean', 0):.5f} / "
                f"{v.get('max', 0):.5f}"
            )
    out.say(f"  corpus {m.get('corpus', '?')} ({m.get('materials', '?')} materials)")
    return s
