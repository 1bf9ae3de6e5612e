"""Placeholder: replaced by its implementation."""

from __future__ import annotations

from core.errors import BrdflabError


def register(sub):
    p = sub.add_parser("compare", help="(not built yet)")
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    raise BrdflabError("not built yet")
