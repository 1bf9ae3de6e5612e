"""File and process helpers shared by the test packages."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path


def digest(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder``, by relative path (to show nothing changed)."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def dead_pid() -> int:
    """The id of a process that has exited (a stand-in for one killed mid-run)."""
    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, check=True
    )
    return int(done.stdout)
