"""Crash-safe writes: atomic files and staging folders that a kill leaves behind."""

from __future__ import annotations

import os

import pytest

from core.atomic import atomic_write, staging_folder
from core.errors import BrdflabError

from ..files import dead_pid


def test_staging_folder_sweeps_what_dead_runs_left_and_keeps_live_ones(tmp_path):
    prefix = ".out.rebin-"
    dead = tmp_path / f"{prefix}{dead_pid()}-x1"
    unnamed = tmp_path / f"{prefix}abc123"  # made before folders carried their owner
    live = tmp_path / f"{prefix}{os.getppid()}-x2"  # another run, still going
    other = tmp_path / ".other.rebin-1-x3"  # another target's
    for folder in (dead, unnamed, live, other):
        (folder / "hdr").mkdir(parents=True)
        (folder / "hdr" / "a.exr").write_bytes(b"torn")
    new = staging_folder(tmp_path, prefix)
    assert new.is_dir() and not any(new.iterdir())
    assert new.name.startswith(f"{prefix}{os.getpid()}-")
    assert not dead.exists() and not unnamed.exists()
    assert live.is_dir() and other.is_dir()
    assert staging_folder(tmp_path, prefix) != new and new.is_dir()  # its own run's: kept


def test_staging_folder_sweeps_only_its_own_targets_folders(tmp_path):
    dead = dead_pid()
    # Glob characters in the target's name, and a target whose name starts like this one's.
    like = tmp_path / f".sample1.export-{dead}-x1"  # what an unescaped "[1]" would match
    longer = tmp_path / f".out.rebin-1.rebin-{dead}-x2"  # target "out.rebin-1"'s folder
    huge = tmp_path / f".out.rebin-{2**40}-x3"  # no such process id
    for folder in (like, longer, huge):
        folder.mkdir()
    staging_folder(tmp_path, ".sample[1].export-")
    staging_folder(tmp_path, ".out.rebin-")
    assert like.is_dir() and longer.is_dir() and not huge.exists()


def test_atomic_write_replaces_whole_or_not_at_all(tmp_path):
    target = tmp_path / "a.bin"
    atomic_write(target, b"old")
    atomic_write(target, b"new", memoryview(b"er"))
    assert target.read_bytes() == b"newer"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]
    with pytest.raises(BrdflabError, match="is a folder"):
        atomic_write(tmp_path, b"x")
    with pytest.raises(BrdflabError, match="does not exist"):
        atomic_write(tmp_path / "no" / "a.bin", b"x")
