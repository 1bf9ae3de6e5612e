"""``brdflab gui``: the operator's window (also what plain ``brdflab`` opens)."""

from __future__ import annotations


def register(sub):
    p = sub.add_parser("gui", help="the operator's GUI (default command)")
    p.add_argument("--rig", default="sim", help="sim or a rig .toml file")
    p.add_argument("--session", help="open this session folder")
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    from app.gui.app import run as run_gui
    from core.errors import ConfigError

    if args.rig != "sim":
        from pathlib import Path

        if not Path(args.rig).is_file():
            raise ConfigError(f"{args.rig}: rig file not found")
    if args.session is not None:
        from pathlib import Path

        if not Path(args.session).is_dir():
            raise ConfigError(f"{args.session}: no such session folder")
    status = run_gui(rig=args.rig, session=args.session)
    return {"status": status}
