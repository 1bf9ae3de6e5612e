"""Running ``brdflab`` in-process the way the CLI tests do."""

from __future__ import annotations

import json

from app.cli.main import main


def run_json(capsys, args):
    """``main([*args, "--json"])``: (exit code, parsed stdout or None, stderr)."""
    capsys.readouterr()
    code = main([*args, "--json"])
    cap = capsys.readouterr()
    return code, (json.loads(cap.out) if cap.out.strip() else None), cap.err


def scan_args(plan, session, *more):
    """``brdflab scan`` on the simulated rig with a fake clock."""
    return [
        "scan",
        "--rig",
        "sim-small",
        "--plan",
        str(plan),
        "--session",
        str(session),
        "--instant",
        *more,
    ]
