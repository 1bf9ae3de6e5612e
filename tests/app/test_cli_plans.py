"""analyze → plan list/show → evaluate, end to end on a small synthetic corpus."""

from __future__ import annotations

import numpy as np
import pytest

from app.cli.main import main
from core import merl, plans
from core.acquisition.arm_angles import plan_scan, reach
from core.brdf import TabulatedBrdf
from core.grid import Grid
from core.materials import corpus as corpus_mod
from devices.config import load_rig

from ..conftest import REPO
from .cli_run import run_json


@pytest.fixture
def small_corpus(tmp_path_factory):
    d = tmp_path_factory.mktemp("corpus")
    assert (
        main(["corpus", "build", "--source", "synthetic:8", "--grid", "16x16x32", "--out", str(d)])
        == 0
    )
    return d


def test_analyze_writes_a_cwb_plan_that_evaluate_uses(small_corpus, tmp_path, capsys, monkeypatch):
    plans_dir = tmp_path / "plans"
    monkeypatch.setenv("BRDFLAB_PLANS", str(plans_dir))
    code, res, _ = run_json(
        capsys,
        ["analyze", "--corpus", str(small_corpus), "--out", str(plans_dir), "--lincomb-n", "0"],
    )
    assert code == 0
    assert res["cwb"]["method"] == "cwb" and res["cwb"]["bins"] > 0
    code, listing, _ = run_json(capsys, ["plan", "list"])
    assert code == 0 and [p["name"] for p in listing["plans"]] == ["cwb"]
    # A broken file beside it is named, and does not hide the others.
    (plans_dir / "broken.npz").write_bytes((plans_dir / "cwb.npz").read_bytes()[:100])
    code, listing, _ = run_json(capsys, ["plan", "list"])
    assert code == 0 and [p["name"] for p in listing["plans"]] == ["cwb"]
    assert [u["file"] for u in listing["unreadable"]] == [str(plans_dir / "broken.npz")]
    assert "not a plan file" in listing["unreadable"][0]["error"]
    (plans_dir / "broken.npz").unlink()
    code, _, err = run_json(capsys, ["plan", "show", str(plans_dir)])
    assert code == 2 and "a folder, not a plan file" in err
    code, shown, _ = run_json(capsys, ["plan", "show", "cwb"])
    assert code == 0 and sum(shown["bins_per_theta_h"]) == shown["bins"]

    truth = tmp_path / "truth.binary"
    assert (
        main(
            ["synth", "ggx", "--param", "roughness=0.3", "--grid", "16x16x32", "--out", str(truth)]
        )
        == 0
    )
    out = tmp_path / "rec.binary"
    for m in ("cwb", "pullpush"):
        code, res, _ = run_json(
            capsys,
            ["evaluate", "--truth", str(truth), "--plan", "cwb", "--method", m, "--out", str(out)],
        )
        assert code == 0, m
        assert 0 <= res["relative_rms"] < 0.5 and res["samples"] == 3 * shown["bins"]
    assert out.stat().st_size == 12 + 3 * 8 * 16 * 16 * 32


def test_evaluate_cwb_solves_a_truth_with_holes_at_plan_bins(small_corpus, tmp_path, capsys):
    out = tmp_path / "p"
    code, _, err = run_json(
        capsys, ["analyze", "--corpus", str(small_corpus), "--out", str(out), "--lincomb-n", "0"]
    )
    assert code == 0, err
    plan = plans.load(out / "cwb.npz")
    truth = tmp_path / "truth.binary"
    assert main(["synth", "ggx", "--param", "roughness=0.3", "--grid", "16x16x32",
                 "--out", str(truth)]) == 0  # fmt: skip
    whole = merl.load(truth)
    rng = np.random.default_rng(20031)
    scores = {}
    for fraction in (0.0, 0.01, 0.05):
        gone = rng.choice(plan.bins, round(fraction * plan.bins.size), replace=False)
        values = whole.values.reshape(3, -1).copy()
        values[:, gone] = np.nan
        holed = tmp_path / f"holes-{fraction:g}.binary"
        merl.save(TabulatedBrdf(values.reshape(whole.values.shape)), holed)
        body = np.fromfile(holed, dtype="<f8", offset=12).reshape(3, -1)
        assert np.all(body[:, gone] == merl.MISSING)  # holes as a MERL file has them: −1
        code, res, err = run_json(
            capsys,
            ["evaluate", "--truth", str(holed), "--plan", str(out / "cwb.npz"), "--method", "cwb"],
        )
        assert code == 0, err
        assert res["plan_bins"] == plan.bins.size and res["plan_bins_missing"] == gone.size
        assert res["bins"] == int(whole.grid.valid.sum()) - gone.size  # scored where it has values
        scores[fraction] = res
    assert scores[0.01]["plan_bins_missing"] > 0
    for key in ("relative_rms", "cosine_weighted_rms", "log_rmse"):
        assert scores[0.01][key] <= 1.5 * scores[0.0][key], key
        assert scores[0.05][key] <= 1.5 * scores[0.0][key], key
    capsys.readouterr()
    assert main(["evaluate", "--truth", str(holed), "--plan", str(out / "cwb.npz"),
                 "--method", "cwb"]) == 0  # fmt: skip
    said = capsys.readouterr().out
    assert f"note: {scores[0.05]['plan_bins_missing']:,} of {plan.bins.size:,} plan bins" in said
    assert "have no value in the truth" in said


def test_evaluate_errors_are_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("BRDFLAB_PLANS", str(tmp_path))
    truth = tmp_path / "t.binary"
    assert main(["synth", "lambert", "--grid", "16x16x32", "--out", str(truth)]) == 0
    code, res, err = run_json(
        capsys, ["evaluate", "--truth", str(truth), "--plan", "nope", "--method", "cwb"]
    )
    assert code == 2 and "no plan named 'nope'" in err and err.count("\n") == 1
    assert res == {"error": err.split("error: ", 1)[1].strip()}


def test_out_of_range_precision_and_noise_are_one_line_errors(
    small_corpus, tmp_path, capsys, monkeypatch
):
    monkeypatch.setenv("BRDFLAB_PLANS", str(tmp_path))
    for bad in ("2", "0", "-1"):
        code, _, err = run_json(
            capsys,
            ["analyze", "--corpus", str(small_corpus), "--out", str(tmp_path / "p"),
             "--precision", bad, "--lincomb-n", "0"],
        )  # fmt: skip
        assert code == 2 and "precision" in err and err.count("\n") == 1, (bad, err)
    assert not (tmp_path / "p" / "cwb.npz").exists()
    truth = tmp_path / "t.binary"
    assert main(["synth", "lambert", "--grid", "16x16x32", "--out", str(truth)]) == 0
    dense = plans.dense(Grid(16, 16, 32)).save(tmp_path / "dense.npz")
    capsys.readouterr()
    code, _, err = run_json(
        capsys,
        ["evaluate", "--truth", str(truth), "--plan", str(dense), "--method", "pullpush",
         "--noise", "-0.5"],
    )  # fmt: skip
    assert code == 2 and "noise" in err and err.count("\n") == 1


def test_analyze_for_a_rig_plans_only_bins_it_reaches(tmp_path, capsys):
    grid = Grid(8, 8, 16)
    c = corpus_mod.build("synthetic:12", tmp_path / "c", grid=grid)
    out = tmp_path / "p"
    code, res, err = run_json(
        capsys,
        ["analyze", "--corpus", str(c.path), "--out", str(out), "--rig", "sim-small",
         "--lincomb-n", "100"],
    )  # fmt: skip
    assert code == 0, err
    near = reach(load_rig("sim-small").geometry.bench(), grid, min_samples=4)
    cwb, lc = plans.load(out / "cwb.npz"), plans.load(out / "lincomb-100.npz")
    assert cwb.meta["rig"] == "sim-small" and cwb.meta["reach_bins"] == int(near.sum())
    assert near.ravel()[cwb.bins].all() and near.ravel()[lc.bins].all()
    assert lc.meta["reach_bins"] == int(near.sum())
    # The CWB plan solves the bins in reach; pull-push extrapolates them into the rest.
    truth = tmp_path / "t.binary"
    assert main(["synth", "ggx", "--param", "roughness=0.3", "--grid", "8x8x16",
                 "--out", str(truth)]) == 0  # fmt: skip
    rec = tmp_path / "r.binary"
    code, res, err = run_json(
        capsys,
        ["evaluate", "--truth", str(truth), "--plan", str(out / "cwb.npz"), "--method", "cwb",
         "--out", str(rec)],
    )  # fmt: skip
    assert code == 0, err
    values = merl.load(rec).values
    assert np.all(np.isfinite(values[:, grid.valid]))  # a whole table, as every method gives
    assert res["bins"] == int(grid.valid.sum())
    t = merl.load(truth).values
    inside = float(np.linalg.norm((values - t)[:, near]) / np.linalg.norm(t[:, near]))
    assert inside < 0.1  # what the solve itself covers
    # compare --max-theta-d: the bins below the grazing limit, where the reach lies.
    code, cmp, err = run_json(capsys, ["compare", str(rec), str(truth), "--max-theta-d", "78.75"])
    upper = (np.arange(grid.n_td) + 1) / grid.n_td * 90.0
    below = grid.valid & (upper <= 78.75)[None, :, None]
    assert code == 0 and cmp["bins"] == int(below.sum()) and not (near & ~below).any()
    assert cmp["relative_rms"] < res["relative_rms"]
    code, _, err = run_json(capsys, ["compare", str(rec), str(truth), "--max-theta-d", "0"])
    assert code == 2 and "--max-theta-d is in (0, 90]" in err
    code, _, err = run_json(
        capsys,
        ["analyze", "--corpus", str(c.path), "--out", str(out), "--rig", "sim-small",
         "--lincomb-n", "2000"],
    )  # fmt: skip
    assert code == 2 and "rig sim-small reaches 1,902 rows" in err


def test_analyze_for_a_rig_keeps_to_its_turntable_limits(tmp_path, capsys):
    grid = Grid(8, 8, 16)
    c = corpus_mod.build("synthetic:12", tmp_path / "c", grid=grid)
    text = (REPO / "resources" / "rigs" / "sim.toml").read_text()
    narrow = tmp_path / "narrow.toml"
    narrow.write_text(text.replace("turntable = [-170.0, 170.0]", "turntable = [-60.0, 60.0]"))
    config = load_rig(narrow)
    assert config.geometry.limits["turntable"].high == 60.0
    out = tmp_path / "p"
    code, _, err = run_json(
        capsys,
        ["analyze", "--corpus", str(c.path), "--out", str(out), "--rig", str(narrow),
         "--lincomb-n", "0"],
    )  # fmt: skip
    assert code == 0, err
    cwb = plans.load(out / "cwb.npz")
    bench = config.geometry.bench()
    wide = reach(bench, grid, min_samples=4)
    assert cwb.meta["reach_bins"] < int(wide.sum())  # the ±60° arm sees less than ±170°
    sched = plan_scan(bench, cwb, limits_deg=(-60.0, 60.0), min_samples=4)
    assert sched.unreachable.size == 0 and np.all(sched.expected >= 4)
