"""The reconstruction commands' provenance and their one-line errors (a review's findings):
export names the plan and corpus a reconstruction used; options are checked before anything
is written; the messages name what the user typed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli.main import main
from app.scan_runner import _with_material
from core import merl, plans
from core.acquisition.session import Session, measured_table
from core.errors import ConfigError, FormatError
from core.grid import Grid
from core.materials import corpus
from core.output import export
from devices.config import load_rig

from . import sim_plan
from .cli_run import run_json, scan_args

GRID = sim_plan.GRID


@pytest.fixture(scope="module")
def corpus_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("corpus") / "c"
    corpus.build("synthetic:12", d, grid=GRID)
    return d


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    root = tmp_path_factory.mktemp("scan")
    plan = sim_plan.tiny_plan().save(root / "tiny.npz")
    assert main(scan_args(plan, root / "s")) == 0
    return root / "s"


def one_line(code, err, *needles):
    assert code == 2 and err.count("\n") == 1, err
    for n in needles:
        assert n in err, (n, err)


def test_export_names_the_plan_and_corpus_the_reconstruction_used(
    scanned, corpus_dir, tmp_path, capsys
):
    other = plans.dense(GRID, name="everything").save(tmp_path / "everything.npz")
    code, _, err = run_json(
        capsys,
        ["reconstruct", str(scanned), "--method", "lincomb", "--plan", str(other),
         "--corpus", str(corpus_dir), "--out", str(tmp_path / "r.binary")],
    )  # fmt: skip
    assert code == 0, err
    kept = scanned / "reconstructions" / "lincomb.binary"
    made = export.provenance_path(kept)
    assert made.is_file()
    code, _, err = run_json(capsys, ["export", str(scanned), "--out", str(tmp_path / "e")])
    assert code == 0, err
    page = next((tmp_path / "e").glob("*-report.html")).read_text()
    assert "everything (dense)" in page and str(corpus_dir.resolve()) in page
    # A later file of the same name (here: written by other means) is not described by it.
    kept.write_bytes((tmp_path / "r.binary").read_bytes()[:-4] + b"\0\0\0\0")
    code, _, err = run_json(capsys, ["export", str(scanned), "--out", str(tmp_path / "e2")])
    assert code == 0, err
    page = next((tmp_path / "e2").glob("*-report.html")).read_text()
    assert "everything (dense)" not in page


def test_cwb_reconstructs_a_scan_that_missed_plan_bins_and_says_how_many(
    scanned, corpus_dir, tmp_path, capsys
):
    # A CWB plan for the session's grid: the scan (of another plan) measured only part of it.
    made = tmp_path / "p"
    code, _, err = run_json(
        capsys, ["analyze", "--corpus", str(corpus_dir), "--out", str(made), "--lincomb-n", "0"]
    )
    assert code == 0, err
    plan = plans.load(made / "cwb.npz")
    measured = measured_table(Session.open(scanned))
    missed = int((~measured.measured().ravel()[plan.bins]).sum())
    assert 0 < missed < plan.bins.size
    out = tmp_path / "cwb.binary"
    args = ["reconstruct", str(scanned), "--method", "cwb", "--plan", str(made / "cwb.npz"),
            "--out", str(out)]  # fmt: skip
    code, res, err = run_json(capsys, args)
    assert code == 0, err
    assert res["plan_bins"] == plan.bins.size and res["plan_bins_missing"] == missed
    table = merl.load(out)
    assert np.all(np.isfinite(table.values[:, GRID.valid]))
    assert np.all(table.values[:, GRID.valid] >= 0)
    # The estimate keeps the measured plan bins (the solve meets every measured equation).
    have = measured.measured().ravel()[plan.bins]
    got = table.values.reshape(3, -1)[:, plan.bins[have]]
    want = measured.values.reshape(3, -1)[:, plan.bins[have]]
    np.testing.assert_allclose(got, np.maximum(want, 0), rtol=1e-5, atol=1e-6)
    kept = scanned / "reconstructions" / "cwb.binary"
    prov = json.loads(export.provenance_path(kept).read_text())
    assert prov["plan_bins_missing"] == missed and prov["plan_bins"] == plan.bins.size
    capsys.readouterr()
    assert main(args) == 0
    said = capsys.readouterr().out
    assert f"note: {missed:,} of {plan.bins.size:,} plan bins" in said
    assert "were not measured" in said


def test_analyze_checks_the_lincomb_options_before_writing(corpus_dir, tmp_path, capsys):
    out = tmp_path / "p"
    base = ["analyze", "--corpus", str(corpus_dir), "--out", str(out)]
    code, _, err = run_json(capsys, [*base, "--lincomb-n", "-3"])
    one_line(code, err, "--lincomb-n", "-3")
    code, _, err = run_json(capsys, [*base, "--lincomb-n", "5", "--lincomb-model", "materials"])
    one_line(code, err, "one row per corpus material (12)")
    code, _, err = run_json(capsys, [*base, "--lincomb-n", "100000"])
    one_line(code, err, "1 to 18,522 rows")
    assert not out.exists()  # nothing written, not even the CWB plan
    (tmp_path / "file").write_text("x")
    code, _, err = run_json(capsys, [*base[:3], "--out", str(tmp_path / "file")])
    one_line(code, err, "exists and is not a folder")
    single = tmp_path / "one"
    corpus.build("synthetic:1", single, grid=GRID)
    code, _, err = run_json(capsys, ["analyze", "--corpus", str(single), "--out", str(out)])
    one_line(code, err, "needs 2 materials or more, this corpus has 1")


def test_messages_name_what_was_typed(scanned, corpus_dir, tmp_path, capsys):
    truth = tmp_path / "t.binary"
    assert main(["synth", "ggx", "--grid", "16x16x32", "--out", str(truth)]) == 0
    # The built-in dense plan on the truth's grid, for evaluate and plan show too.
    code, res, err = run_json(
        capsys, ["evaluate", "--truth", str(truth), "--plan", "dense", "--method", "pullpush"]
    )
    assert code == 0 and res["relative_rms"] < 1e-6, err
    code, res, err = run_json(capsys, ["plan", "show", "dense"])
    assert code == 0 and res["bins"] == int(Grid().valid.sum())
    code, _, err = run_json(
        capsys, ["evaluate", "--truth", str(truth), "--plan", "dense", "--method", "lincomb"]
    )
    one_line(code, err, "method lincomb needs a corpus: --corpus DIR")
    code, _, err = run_json(capsys, ["plan", "list", "--plans", str(tmp_path / "nope")])
    one_line(code, err, "no such folder")
    code, _, err = run_json(capsys, ["plan", "list", "--plans", str(truth)])
    one_line(code, err, "not a folder")
    code, _, err = run_json(
        capsys,
        ["reconstruct", str(tmp_path / "nosession"), "--method", "pullpush",
         "--out", str(tmp_path / "x.binary")],
    )  # fmt: skip
    one_line(code, err, "no such session folder")
    code, _, err = run_json(
        capsys,
        ["reconstruct", str(scanned), "--method", "cwb", "--plan", "dense",
         "--out", str(tmp_path / "x.binary")],
    )  # fmt: skip
    one_line(code, err, "plan dense is a dense plan, not a CWB plan")
    code, _, err = run_json(
        capsys,
        ["scan", "--rig", "sim-small", "--plan", "dense", "--grid", "8x8x16", "--session",
         str(tmp_path / "s"), "--instant", "--material", "ggx(rough=0.2)"],
    )  # fmt: skip
    one_line(code, err, "--material 'ggx(rough=0.2)': ggx: unknown parameter 'rough'")
    assert not (tmp_path / "s").exists()
    code, _, err = run_json(
        capsys,
        ["corpus", "build", "--source", "synthetic:4", "--grid", "16x16x32", "--paper-holdout",
         "--out", str(tmp_path / "c")],
    )  # fmt: skip
    one_line(code, err, "cannot leave out 'dark-red-paint'")


def test_a_failed_first_corpus_build_leaves_no_folder(tmp_path):
    src = tmp_path / "merl"
    src.mkdir()
    (src / "broken.binary").write_bytes(np.asarray([90, 90, 180], np.int32).tobytes() + b"\0" * 8)
    with pytest.raises(FormatError, match=r"broken\.binary"):
        corpus.build(f"merl:{src}", tmp_path / "out", grid=GRID)
    assert not (tmp_path / "out").exists()


def test_material_is_checked_as_the_camera_reads_it_analytic_or_a_merl_file(tmp_path):
    config = load_rig("sim-small")
    table = tmp_path / "m.binary"
    assert main(["synth", "lambert", "--grid", "8x8x16", "--out", str(table)]) == 0
    assert _with_material(config, str(table)).roles["camera"].settings["material"] == str(table)
    assert _with_material(config, " ggx(roughness=0.3)").roles["camera"].settings["material"] == (
        "ggx(roughness=0.3)"
    )
    with pytest.raises(ConfigError, match=r"--material 'ggx\(rough=0.2\)': ggx: unknown"):
        _with_material(config, "ggx(rough=0.2)")
    with pytest.raises(ConfigError, match=r"--material .*nope\.binary"):
        _with_material(config, str(tmp_path / "nope.binary"))


def test_a_file_given_as_a_session_and_a_plan_with_bad_metadata_are_named(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    code, _, err = run_json(
        capsys,
        ["reconstruct", str(tmp_path / "f"), "--method", "pullpush", "--out", str(tmp_path / "x")],
    )
    one_line(code, err, "a file, not a session folder")
    folder = tmp_path / "plans"
    folder.mkdir()
    plans.dense(Grid(8, 8, 16)).save(folder / "good.npz")
    np.savez(folder / "odd.npz", bins=np.arange(3), channels=np.full(3, -1, np.int8),
             grid=np.asarray([8, 8, 16]), meta=np.asarray("[1]"))  # fmt: skip
    code, res, err = run_json(capsys, ["plan", "list", "--plans", str(folder)])
    assert code == 0, err
    assert [p["name"] for p in res["plans"]] == ["dense"]
    assert "not a JSON object" in res["unreadable"][0]["error"]
