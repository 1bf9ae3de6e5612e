"""``brdflab compare A.binary B.binary``: error metrics of A against B (B is the truth)."""

from __future__ import annotations

import dataclasses

import numpy as np

from core import merl, metrics
from core.errors import ConfigError

# Rows of the table: metric key, label, and how a value is shown.
_ROWS = (
    ("relative_rms", "relative RMS", lambda v: f"{100 * v:.3f} %"),
    ("cosine_weighted_rms", "cos-weighted RMS", lambda v: f"{100 * v:.3f} %"),
    ("log_rmse", "log RMSE", lambda v: f"{v:.5f}"),
)


def register(sub):
    p = sub.add_parser(
        "compare",
        help="error metrics of A against B (relative RMS, cosine-weighted, log RMSE)",
        description="Error metrics of estimate A against truth B on the bins that are "
        "physically valid and measured in both.",
    )
    p.add_argument("estimate", metavar="A", help="MERL .binary file to judge")
    p.add_argument("truth", metavar="B", help="MERL .binary file taken as the truth")
    p.add_argument(
        "--max-theta-d",
        type=float,
        metavar="DEG",
        help="only bins whose θd range ends at or below DEG, e.g. 78.5: the binning's grazing "
        "limit, beyond which a rig measures nothing and a reconstruction only extrapolates",
    )
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    estimate = merl.load(args.estimate)
    truth = merl.load(args.truth)
    where = ""
    if args.max_theta_d is not None:
        if not 0.0 < args.max_theta_d <= 90.0:
            raise ConfigError(f"--max-theta-d is in (0, 90] degrees, not {args.max_theta_d:g}")
        keep = truth.grid.theta_d_below(args.max_theta_d)[None, :, None]
        truth = dataclasses.replace(truth, values=np.where(keep, truth.values, np.nan))
        where = f" with θd ≤ {args.max_theta_d:g}°"
    result = {"estimate": args.estimate, "truth": args.truth, **metrics.compare(estimate, truth)}
    result["max_theta_d"] = args.max_theta_d
    out.say(f"{args.estimate} against {args.truth} (truth), {result['bins']:,} bins{where}")
    out.say(f"  {'metric':<18}{'all':>12}{'R':>12}{'G':>12}{'B':>12}")
    for key, label, fmt in _ROWS:
        cells = [result[key], *result["per_channel"][key]]
        out.say(f"  {label:<18}" + "".join(f"{fmt(v):>12}" for v in cells))
    return result
