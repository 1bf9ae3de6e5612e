"""``brdflab info FILE.binary``: what a MERL file holds."""

from __future__ import annotations

from core import merl


def register(sub):
    p = sub.add_parser("info", help="dimensions, valid bins, ranges and mean colour of a MERL file")
    p.add_argument("file", help="MERL .binary file")
    p.set_defaults(func=run)
    return p


def summarize(brdf) -> dict:
    """Facts about a table: dims, bins measured and physically valid, ranges, mean colour."""
    valid = brdf.grid.valid
    measured = brdf.measured()
    use = valid & measured
    vals = brdf.values[:, use]
    finite_any = vals.size > 0
    return {
        "name": brdf.name,
        "dims": list(brdf.grid.shape),
        "bins": brdf.grid.size,
        "valid_bins": int(valid.sum()),
        "measured_bins": int(measured.sum()),
        "measured_valid_bins": int(use.sum()),
        "min": vals.min(axis=1).tolist() if finite_any else None,
        "max": vals.max(axis=1).tolist() if finite_any else None,
        "mean": vals.mean(axis=1).tolist() if finite_any else None,
    }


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
