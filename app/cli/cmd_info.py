"""``brdflab info FILE.binary``: what a MERL file holds."""

from __future__ import annotations

from core import merl
from core.output.table_stats import summarize  # also imported from here by cmd_synth


def register(sub):
    p = sub.add_parser("info", help="dimensions, valid bins, ranges and mean colour of a MERL file")
    p.add_argument("file", help="MERL .binary file")
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    brdf = merl.load(args.file)
    s = summarize(brdf)
    s["file"] = args.file
    out.say(f"{args.file}: {s['name']}")
    out.say(f"  dims        {' x '.join(map(str, s['dims']))} ({s['bins']:,} bins per channel)")
    out.say(f"  valid bins  {s['valid_bins']:,} (both directions above the horizon)")
    out.say(
        f"  measured    {s['measured_bins']:,} bins, {s['measured_valid_bins']:,} of them valid"
    )
    if s["mean"] is not None:
        fmt = lambda v: " ".join(f"{x:.4g}" for x in v)  # noqa: E731
        out.say(f"  min (RGB)   {fmt(s['min'])} 1/sr")
        out.say(f"  max (RGB)   {fmt(s['max'])} 1/sr")
        out.say(f"  mean (RGB)  {fmt(s['mean'])} 1/sr")
    return s
