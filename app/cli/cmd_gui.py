"""``brdflab gui``: the operator's window."""

from __future__ import annotations

from core.errors import BrdflabError


def register(sub):
    p = sub.add_parser("gui", help="the operator's GUI (default command)")
    p.add_argument("--rig", default="sim", help="sim or a rig .toml file")
    p.add_argument("--session", help="open this session folder")
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    raise BrdflabError("the GUI is not part of this build yet; use the command-line tools")
