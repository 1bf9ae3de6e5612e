"""The command line's shared behaviour: --json anywhere, valid JSON, one-line errors."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from app.cli.main import main
from core.atomic import atomic_write
from core.errors import BrdflabError
from core.grid import Grid


@pytest.fixture
def lambert(tmp_path):
    path = tmp_path / "l.binary"
    assert main(["synth", "lambert", "--grid", "8x8x16", "--out", str(path)]) == 0
    return path


@pytest.mark.parametrize("where", ["before", "after"])
def test_json_before_or_after_the_command(lambert, capsys, where):
    capsys.readouterr()
    args = ["info", str(lambert)]
    args = ["--json", *args] if where == "before" else [*args, "--json"]
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["dims"] == [8, 8, 16]


def test_non_finite_numbers_become_null_so_json_stays_valid(lambert, tmp_path, capsys):
    zero = tmp_path / "zero.binary"
    zero.write_bytes(struct.pack("<3i", 8, 8, 16) + np.zeros(3 * 8 * 8 * 16).tobytes())
    capsys.readouterr()
    assert main(["compare", str(lambert), str(zero), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)  # would fail on a bare Infinity
    assert result["relative_rms"] is None and result["log_rmse"] > 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["render", "{f}", "--view", "sphere", "--out", "{d}/x.png", "--size", "100000"],
            "1..16384",
        ),
        (
            ["render", "{f}", "--view", "sphere", "--out", "{d}/x.png", "--exposure", "nan"],
            "finite",
        ),
        (["synth", "lambert", "--grid", "5000x1x1", "--out", "{d}/g.binary"], "1..4096"),
        (["synth", "lambert", "--grid", "8x8x16", "--out", "{d}"], "is a folder"),
        (["synth", "lambert", "--grid", "8x8x16", "--out", "{f}/x.binary"], "is not a folder"),
    ],
)
def test_bad_requests_end_in_one_line(lambert, tmp_path, capsys, args, message):
    capsys.readouterr()
    args = [a.format(f=lambert, d=tmp_path) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_atomic_write_replaces_whole_and_names_the_target(tmp_path):
    target = tmp_path / "a.bin"
    atomic_write(target, b"one")
    atomic_write(target, b"two", b"three")
    assert target.read_bytes() == b"twothree"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]
    with pytest.raises(BrdflabError, match=r"is a folder"):
        atomic_write(tmp_path, b"x")


def test_grid_refuses_sizes_a_file_header_could_not_hold():
    with pytest.raises(ValueError, match=r"1\.\.4096"):
        Grid(5000, 1, 1)


def test_ctrl_c_while_the_commands_load_is_one_line(monkeypatch, capsys):
    from app.cli import main as cli

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["info", "x.binary"]) == 130
    assert capsys.readouterr().err == "brdflab: interrupted\n"
