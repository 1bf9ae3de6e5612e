"""``brdflab compare`` and ``brdflab render``: results, files written, one-line errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from app.cli.main import main
from core import merl
from core.grid import Grid
from core.tabulate import tabulate


def cli(argv: list[str]) -> int:
    """Exit status of ``brdflab argv``, whether it returns or argparse exits."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def glossy(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    h = wi + wo
    cos_h = np.clip(h[:, 2] / np.linalg.norm(h, axis=1), 0, 1)
    return np.array([0.3, 0.2, 0.1]) + 2.0 * cos_h[:, None] ** 40


@pytest.fixture
def table(tmp_path, small_grid):
    return merl.save(tabulate(glossy, small_grid, name="glossy"), tmp_path / "glossy.binary")


def test_compare_with_itself_is_zero(table, capsys):
    assert cli(["compare", str(table), str(table), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("relative_rms", "cosine_weighted_rms", "log_rmse"):
        assert result[key] == 0.0
        assert result["per_channel"][key] == [0.0, 0.0, 0.0]
    assert result["bins"] > 0
    assert result["estimate"] == result["truth"] == str(table)


def test_compare_prints_a_table(table, tmp_path, small_grid, capsys):
    brighter = tabulate(lambda wi, wo: 1.02 * glossy(wi, wo), small_grid)
    other = merl.save(brighter, tmp_path / "brighter.binary")
    assert cli(["compare", str(other), str(table)]) == 0
    text = capsys.readouterr().out
    assert "relative RMS" in text
    assert "2.000 %" in text  # 2 % too bright, in every channel


def test_compare_of_different_grids_is_an_error(table, tmp_path, capsys):
    coarse = tabulate(glossy, Grid(8, 8, 16))
    other = merl.save(coarse, tmp_path / "coarse.binary")
    assert cli(["compare", str(other), str(table)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "grids differ" in err


@pytest.mark.parametrize("view", ["sphere", "slice", "polar"])
def test_render_writes_each_view(table, tmp_path, view, capsys):
    out = tmp_path / f"{view}.png"
    assert cli(["render", str(table), "--view", view, "--out", str(out), "--size", "96"]) == 0
    img = cv2.imread(str(out))
    assert img is not None
    assert img.shape[2] == 3
    assert img.max() > 0
    assert str(out) in capsys.readouterr().out


def test_render_options_reach_the_image(table, tmp_path, capsys):
    out = tmp_path / "s.png"
    argv = ["render", str(table), "--view", "sphere", "--out", str(out), "--size", "40"]
    assert cli([*argv, "--light", "90,0", "--exposure", "0.5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["light"] == pytest.approx([90.0, 0.0])
    assert result["exposure"] == 0.5
    assert (result["width"], result["height"]) == (40, 40)
    img = cv2.imread(str(out))
    assert not img[:, :18].any()  # light from the right: the left half stays dark
    assert img[:, 22:].any()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["render", "{missing}", "--view", "sphere", "--out", "{tmp}/x.png"], "no such file"),
        (["render", "{table}", "--view", "cube", "--out", "{tmp}/x.png"], "invalid choice"),
        (["render", "{table}", "--view", "sphere", "--out", "{tmp}/no/x.png"], "does not exist"),
        (
            ["render", "{table}", "--view", "sphere", "--out", "{tmp}/x.png", "--light", "4"],
            "THETA",
        ),
        (["render", "{table}", "--view", "polar", "--out", "{tmp}/x.png", "--theta-i", "95"], "90"),
        (["compare", "{missing}", "{table}"], "no such file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(table, tmp_path, capsys, argv, message):
    fill = {"missing": tmp_path / "missing.binary", "table": table, "tmp": tmp_path}
    assert cli([a.format(**fill) for a in argv]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1
    assert message in captured.err
    assert not (tmp_path / "x.png").exists()
