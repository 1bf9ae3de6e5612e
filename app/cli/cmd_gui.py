"""``brdflab gui``: the operator's window (also what plain ``brdflab`` opens)."""

from __future__ import annotations


def register(sub):
    p = sub.add_parser("gui", help="the operator's GUI (default command)")
    p.add_argument("--rig", default="sim", help="sim, sim-small, sim-light or a rig .toml file")
    p.add_argument(
        "--session",
        help="open this session folder (with --demo: a new folder the demo scans into)",
    )
    p.add_argument(
        "--demo",
        action="store_true",
        help="drive the GUI through a whole simulated session (calibrate, plan, scan, "
        "reconstruct), take a screenshot of every page, export the BRDF, EXR slices and the "
        "report into the session and exit (needs --screenshots, --session)",
    )
    p.add_argument("--screenshots", metavar="DIR", help="with --demo: folder for the PNGs")
    p.add_argument(
        "--timeout",
        type=float,
        default=120.0,
        metavar="S",
        help="with --demo: give up after this many seconds (default 120)",
    )
    p.add_argument(
        "--plans",
        metavar="DIR",
        help="with --demo: measure with a photo plan of this folder instead of the quick plan "
        "(needs --plan, --corpus, --material)",
    )
    p.add_argument("--plan", metavar="NAME", help="with --plans: the plan (e.g. photos-20)")
    p.add_argument("--corpus", metavar="DIR", help="with --plans: the corpus of its method")
    p.add_argument(
        "--material", metavar="FILE", help="with --plans: the simulated sample (MERL .binary)"
    )
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    from pathlib import Path

    from core.errors import ConfigError

    if args.demo:
        return _demo(args, out)
    if args.screenshots is not None:
        raise ConfigError("--screenshots goes with --demo")
    for flag in ("plans", "plan", "corpus", "material"):
        if getattr(args, flag) is not None:
            raise ConfigError(f"--{flag} goes with --demo")
    from app.gui.app import run as run_gui

    if args.rig != "sim" and not Path(args.rig).is_file():
        raise ConfigError(f"{args.rig}: rig file not found")
    if args.session is not None and not Path(args.session).is_dir():
        raise ConfigError(f"{args.session}: no such session folder")
    status = run_gui(rig=args.rig, session=args.session)
    return {"status": status}


def _demo(args, out) -> dict:
    from pathlib import Path

    from app.gui.app import run_demo
    from core.errors import ConfigError
    from devices.config import is_simulated

    if not is_simulated(args.rig):
        raise ConfigError("--demo runs on a simulated rig only (--rig sim or sim-small)")
    if not args.screenshots or not args.session:
        raise ConfigError("--demo needs --screenshots DIR and --session DIR")
    if args.timeout <= 0:
        raise ConfigError("--timeout must be positive")
    measure = None
    given = [k for k in ("plans", "plan", "corpus", "material") if getattr(args, k)]
    if given:
        from app.gui.demo import Measure

        missing = [f"--{k}" for k in ("plans", "plan", "corpus", "material") if k not in given]
        if missing:
            raise ConfigError(f"--demo with a photo plan needs {', '.join(missing)} too")
        for flag in ("plans", "corpus"):
            if not Path(getattr(args, flag)).is_dir():
                raise ConfigError(f"--{flag} {getattr(args, flag)}: no such folder")
        measure = Measure(Path(args.plans), args.plan, Path(args.corpus), args.material)
    result = run_demo(
        measure=measure,
        rig=args.rig,
        screenshots=args.screenshots,
        session=args.session,
        timeout_s=args.timeout,
        log=lambda line: out.say(f"demo: {line}"),
    )
    out.say(f"demo finished: {len(result['screenshots'])} screenshots in {args.screenshots}")
    out.say(f"exported {result['exported']}")
    others = len(result.get("files", [])) - 1
    if others > 0:
        out.say(f"  and {others} more files beside it (EXR slices, previews, the report)")
    return result
