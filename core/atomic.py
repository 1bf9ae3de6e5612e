"""Crash-safe file writes: write a temporary sibling, fsync, rename over the target.

A reader (or a crash) sees either the old file or the whole new one, never a torn one. Sets of
files are written into a hidden staging folder (:func:`staging_folder`) and moved in by renames.
"""

from __future__ import annotations

import contextlib
import glob
import os
import re
import shutil
import tempfile
from pathlib import Path

from core.errors import BrdflabError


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


def staging_folder(parent: str | os.PathLike, prefix: str) -> Path:
    """A new hidden staging folder ``parent/<prefix><pid>-…``, after sweeping stale ones.

    A run that ends in any other way than a kill removes its own staging folder; a kill -9
    leaves it. Folders of this prefix whose owner (the process id in the name) is no longer
    running are removed first, so a crash leaves nothing behind for long, while a run staging
    the same target at the same time keeps its folder.

    Parameters
    ----------
    parent : path
        Existing folder to stage in (the target's, so the final rename stays in one file
        system).
    prefix : str
        Name prefix shared by every staging folder of one target, e.g. ``".out.rebin-"``.

    Returns
    -------
    Path of the new, empty folder.
    """
    parent = Path(parent)
    # <prefix><pid>-<mkdtemp's suffix, which has no "-">, or a name from before the pid.
    ours = re.compile(re.escape(prefix) + r"(?:([0-9]+)-)?[^-]*")
    for stale in parent.glob(f"{glob.escape(prefix)}*"):
        name = ours.fullmatch(stale.name)
        if name is None or not stale.is_dir():
            continue  # another target's whose name starts like ours
        if name[1] is None or not _running(int(name[1])):
            shutil.rmtree(stale, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}-", dir=parent))


def _running(pid: int) -> bool:
    """Whether a process ``pid`` exists on this machine (0 and out-of-range ids: no).

    Another machine's processes are not seen: staging in a folder that several machines write
    at the same time is not supported.
    """
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except PermissionError:
        return True  # someone else's, and running
    except (OSError, OverflowError):
        return False  # ProcessLookupError: gone
    return True
