"""``brdflab synth``: analytic materials to MERL files from the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli.main import main
from core import merl
from core.grid import MERL_GRID
from core.materials.models.registry import MODELS


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def test_synth_lambert_writes_albedo_over_pi(tmp_path, capsys):
    out = tmp_path / "white.binary"
    rc = main(
        ["synth", "lambert", "--param", "albedo=0.5", "--grid", "16x16x32", "--out", str(out)]
    )
    assert rc == 0
    brdf = merl.load(out)
    assert brdf.grid.shape == (16, 16, 32)
    # Every bin a direction pair above the horizon reaches holds ρ/π; the others are missing.
    reach = brdf.grid.reachable
    np.testing.assert_allclose(brdf.values[:, reach], 0.5 / np.pi, rtol=1e-12)
    assert np.isnan(brdf.values[:, ~reach]).all()
    assert str(out) in capsys.readouterr().out


def test_synth_json_reports_model_params_and_dims(tmp_path, capsys):
    out = tmp_path / "gold.binary"
    argv = [
        "synth",
        "ggx",
        "--param",
        "roughness=0.1",
        "--param",
        "fresnel=gold",
        "--param",
        "diffuse=0.1,0.2,0.3",
        "--grid",
        "8x8x16",
        "--name",
        "gold-ish",
        "--out",
        str(out),
        "--json",
    ]
    assert main(argv) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["out"] == str(out) and result["model"] == "ggx"
    assert result["dims"] == [8, 8, 16] and result["name"] == "gold-ish"
    assert result["params"]["roughness"] == 0.1 and result["params"]["diffuse"] == [0.1, 0.2, 0.3]
    assert result["params"]["fresnel"] == "conductor" and len(result["params"]["eta"]) == 3
    assert result["tabulation"] == "lower-edge"
    assert out.is_file()


def test_synth_mixture_from_the_command_line(tmp_path):
    out = tmp_path / "mix.binary"
    spec = "components=0.5*lambert(albedo=0.8,0.4,0.2) + 0.5*ward(alpha=0.1)"
    assert main(["synth", "mixture", "--param", spec, "--grid", "8x8x16", "--out", str(out)]) == 0
    assert np.array_equal(merl.load(out).measured(), merl.load(out).grid.reachable)


def test_synth_list_names_every_model(capsys):
    assert main(["synth", "--list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["models"]
    assert set(listed) == set(MODELS)
    assert listed["lambert"] == {"albedo": "0.8"}
    assert main(["synth", "--list"]) == 0
    assert len(_lines(capsys.readouterr().out)) == len(MODELS)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["plaster"], "unknown model 'plaster'"),
        (["ggx", "--param", "rough=0.1"], "ggx: unknown parameter 'rough'"),
        (["ggx", "--param", "roughness=-1"], "ggx: roughness must be in"),
        (["ggx", "--param", "roughness"], "--param needs KEY=VALUE"),
        (["lambert", "--grid", "16x16"], "grid must look like 90x90x180"),
        (["lambert", "--grid", "0x16x32"], "grid 0x16x32"),
    ],
)
def test_synth_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    out = tmp_path / "x.binary"
    assert main(["synth", *args, "--out", str(out)]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and err[0].startswith("brdflab: error: ") and message in err[0]
    assert not out.exists()


def test_synth_needs_a_model_and_an_output(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "x.binary")]) == 2
    assert "needs a MODEL" in capsys.readouterr().err
    assert main(["synth", "lambert"]) == 2
    assert "needs --out" in capsys.readouterr().err


def test_synth_error_is_json_with_json(tmp_path, capsys):
    assert main(["synth", "plaster", "--out", str(tmp_path / "x.binary"), "--json"]) == 2
    assert "unknown model" in json.loads(capsys.readouterr().out)["error"]


@pytest.mark.slow
def test_synth_full_resolution(tmp_path, capsys):
    out = tmp_path / "lambert.binary"
    assert main(["synth", "lambert", "--param", "albedo=0.5", "--out", str(out)]) == 0
    brdf = merl.load(out, require_merl_dims=True)
    assert out.stat().st_size == 34_992_012
    # Every bin a valid direction pair reaches holds ρ/π, also those whose lower edge (where
    # brdflab tabulates) dips below the horizon: they are evaluated at a valid point inside.
    reach = MERL_GRID.reachable
    assert reach.sum() == 1_114_044 and not (MERL_GRID.valid & ~reach).any()
    np.testing.assert_allclose(brdf.values[:, reach], 0.5 / np.pi, rtol=1e-12)
    assert np.isnan(brdf.values[:, ~reach]).all()
    assert "90 x 90 x 180" in capsys.readouterr().out
