"""Running ``brdflab`` in-process the way the CLI tests do."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from app.cli.main import main

from ..conftest import REPO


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


def kill_after_photos(args, session: Path, photos: int = 1) -> None:
    """Run ``brdflab *args`` in a process and kill -9 it once ``photos`` journal lines exist."""
    cmd = [sys.executable, "-m", "app.cli.main", *args]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    journal = session / "journal.jsonl"
    try:
        deadline = time.monotonic() + 60
        while not (journal.is_file() and journal.read_bytes().count(b"\n") >= photos):
            assert proc.poll() is None, "the scan ended before it could be killed"
            assert time.monotonic() < deadline, f"no {photos} journal line(s) within 60 s"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
