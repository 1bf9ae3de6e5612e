"""Crash-safe file writes: write a temporary sibling, fsync, rename over the target.

A reader (or a crash) sees either the old file or the whole new one, never a torn one.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from .errors import BrdflabError


def atomic_write(path: str | os.PathLike, *chunks: bytes | memoryview) -> Path:
    """Write ``chunks`` to ``path`` atomically.

    Raises
    ------
    BrdflabError
        The target folder does not exist.
    """
    path = Path(path)
    if path.is_dir():
        raise BrdflabError(f"{path}: is a folder; give a file name")
    if not path.parent.is_dir():
        what = "is not a folder" if path.parent.exists() else "does not exist"
        raise BrdflabError(f"{path}: cannot write, {path.parent} {what}")
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            for chunk in chunks:
                f.write(chunk)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:
        raise BrdflabError(f"{path}: cannot write: {err.strerror or err}") from None
    finally:
        tmp.unlink(missing_ok=True)
    fsync_dir(path.parent)
    return path


def fsync_file(path: str | os.PathLike) -> None:
    """Flush a file (or folder) already written to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: str | os.PathLike) -> None:
    """Make a rename in ``path`` durable; a no-op where folders cannot be fsynced."""
    with contextlib.suppress(OSError):
        fsync_file(path)
