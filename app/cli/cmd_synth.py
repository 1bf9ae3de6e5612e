"""``brdflab synth MODEL [--param k=v ...] --out F``: an analytic material as a MERL file."""

from __future__ import annotations

from core import merl
from core.errors import ConfigError
from core.grid import MERL_GRID, TABULATION, parse_grid
from core.materials.models import registry
from core.tabulate import tabulate

from .cmd_info import summarize


def register(sub):
    p = sub.add_parser(
        "synth",
        help="tabulate an analytic material (lambert, ggx, ...) into a MERL file",
        description="Tabulate an analytic material onto a half/diff grid and write a MERL "
        "file. Colours are R,G,B triples or one number; see --list for models.",
    )
    p.add_argument("model", nargs="?", help=f"one of: {', '.join(registry.MODELS)}")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="model parameter, repeatable (e.g. albedo=0.5 or albedo=0.8,0.5,0.2)",
    )
    p.add_argument("--grid", default=str(MERL_GRID), help="θh x θd x φd bins (default %(default)s)")
    p.add_argument("--name", default=None, help="material name (default: the model)")
    p.add_argument("--out", help="MERL .binary file to write")
    p.add_argument("--list", action="store_true", help="list the models and their parameters")
    p.set_defaults(func=run)
    return p


def parse_params(items: list[str]) -> dict[str, str]:
    """``["albedo=0.5", ...]`` → ``{"albedo": "0.5"}``; the registry parses the values."""
    params: dict[str, str] = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError(f"--param needs KEY=VALUE, got {item!r}")
        params[key.strip()] = value.strip()
    return params


def _list(out) -> dict:
    models = {name: registry.parameters(name) for name in registry.MODELS}
    for name, params in models.items():
        listed = ", ".join(f"{k}={_show(v)}" for k, v in params.items())
        out.say(f"{name:18s} {listed}")
    return {"models": {name: {k: _show(v) for k, v in p.items()} for name, p in models.items()}}


def _show(value: object) -> str:
    if isinstance(value, tuple | list):
        return ",".join(f"{v:g}" for v in value)
    return str(value)


def run(args, out) -> dict:
    if args.list:
        return _list(out)
    if not args.model:
        raise ConfigError(f"synth needs a MODEL (one of {', '.join(registry.MODELS)}) or --list")
    if not args.out:
        raise ConfigError("synth needs --out FILE")
    grid = parse_grid(args.grid)
    params = parse_params(args.param)
    material = registry.make(args.model, **params)
    name = args.name or material.name
    brdf = tabulate(
        material.eval,
        grid,
        name=name,
        meta={"model": material.model, "params": material.params()},
    )
    path = merl.save(brdf, args.out)
    s = summarize(brdf)
    result = {
        "out": str(path),
        "model": material.model,
        "params": material.params(),
        "tabulation": TABULATION,
        **s,
    }
    out.say(f"{path}: {material!r}")
    out.say(f"  dims        {' x '.join(map(str, s['dims']))} ({s['bins']:,} bins per channel)")
    out.say(f"  valid bins  {s['valid_bins']:,}, tabulated at bin {TABULATION}s")
    if s["mean"] is not None:
        out.say(f"  max (RGB)   {' '.join(f'{x:.4g}' for x in s['max'])} 1/sr")
        out.say(f"  mean (RGB)  {' '.join(f'{x:.4g}' for x in s['mean'])} 1/sr")
    return result
