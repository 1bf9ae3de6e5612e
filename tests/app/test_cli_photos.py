"""analyze --photos → plan show/list → evaluate the ideal → scan and reconstruct, on 16×16×32."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from app.cli.main import main
from app.session_reconstruction import reconstruct_session
from core import merl, plans
from core.acquisition.bench import Bench
from core.acquisition.session import Session
from core.materials import corpus
from core.metrics import relative_rms
from core.planning.footprint import footprint_theta_h

from .cli_run import kill_after_photos, run_json, scan_args
from .test_cli_bad_input import one_line_error

GRID = "16x16x32"


@pytest.fixture(scope="module")
def corpus_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("corpus")
    assert (
        main(["corpus", "build", "--source", "synthetic:8", "--grid", GRID, "--out", str(d)]) == 0
    )
    return d


@pytest.fixture(scope="module")
def truth(tmp_path_factory):
    f = tmp_path_factory.mktemp("truth") / "truth.binary"
    spec = ["synth", "ggx", "--param", "roughness=0.15", "--grid", GRID, "--out", str(f)]
    assert main(spec) == 0
    return f


@pytest.fixture(scope="module")
def plan_dir(corpus_dir, tmp_path_factory):
    d = tmp_path_factory.mktemp("plans")
    code = main(
        [
            "analyze",
            "--corpus",
            str(corpus_dir),
            "--out",
            str(d),
            "--rig",
            "sim-small",
            "--photos",
            "1,3",
            "--photo-step",
            "10",
            "--loo-materials",
            "4",
        ]
    )
    assert code == 0
    return d


def test_analyze_writes_photo_plans_that_plan_show_and_list_print(plan_dir, capsys, monkeypatch):
    assert sorted(p.name for p in plan_dir.glob("*.npz")) == ["photos-1.npz", "photos-3.npz"]
    p = plans.load(plan_dir / "photos-3.npz")
    assert p.method == "footprint-fit" and p.meta["kind"] == "photos"
    assert len(p.data["arm_angles_deg"]) == 3 and p.meta["rig"] == "sim-small"
    monkeypatch.setenv("BRDFLAB_PLANS", str(plan_dir))
    code, shown, _ = run_json(capsys, ["plan", "show", "photos-3"])
    assert code == 0 and len(shown["arm_angles_deg"]) == 3 and len(shown["photos"]) == 3
    assert all(ph["bins"] > 0 for ph in shown["photos"])
    capsys.readouterr()
    assert main(["plan", "show", "photos-3"]) == 0
    text = capsys.readouterr().out
    assert "arm angles" in text and "footprint" in text and "predicted error" in text
    code, listing, _ = run_json(capsys, ["plan", "list"])
    assert code == 0 and [q["name"] for q in listing["plans"]] == ["photos-1", "photos-3"]


def test_evaluate_a_photo_plan_on_the_sim_rig(plan_dir, corpus_dir, truth, tmp_path, capsys):
    out = tmp_path / "r.binary"
    args = ["evaluate", "--truth", str(truth), "--plan", str(plan_dir / "photos-3.npz")]
    args += ["--rig", "sim-small", "--corpus", str(corpus_dir), "--out", str(out)]
    code, res, err = run_json(capsys, args)
    assert code == 0, err
    assert res["method"] == "footprint-fit" and res["photos"] == 3 and res["noise"] == 0.02
    for key in ("cosine_weighted_rms", "relative_rms", "relative_rms_below_grazing", "log_rmse"):
        assert np.isfinite(res[key]), key
    assert res["cosine_weighted_rms"] < 1.0
    assert res["pixel_positions"]  # the rig is known: the truth sampled where the pixels lie
    est = merl.load(out)
    assert np.all(np.isfinite(est.values[:, est.grid.valid]))
    # Pull-push from the same ideal, and a method that needs a corpus without one.
    code, pp, _ = run_json(capsys, [*args[:-4], "--method", "pullpush", "--noise", "0"])
    assert code == 0 and pp["method"] == "pullpush" and pp["noise"] == 0.0
    msg = one_line_error(capsys, args[:7])
    assert "--corpus" in msg


def test_bad_photos_values_are_one_line_errors(corpus_dir, tmp_path, capsys):
    base = [
        "analyze",
        "--corpus",
        str(corpus_dir),
        "--out",
        str(tmp_path / "p"),
        "--rig",
        "sim-small",
    ]
    for bad, what in (
        ("0", "at least 1 photo"),
        ("x", "not a whole number"),
        ("3,,4", "empty item"),
        ("-2", "at least 1 photo"),
    ):
        assert what in one_line_error(capsys, [*base, "--photos", bad])
    assert "needs --rig" in one_line_error(capsys, [*base[:-2], "--photos", "3"])
    assert "only" in one_line_error(capsys, [*base, "--photos", "500"])
    assert not (tmp_path / "p").exists()


def test_a_scan_of_a_photo_plan_reconstructs_with_the_plans_method(
    plan_dir, corpus_dir, tmp_path, capsys
):
    session = tmp_path / "s"
    capsys.readouterr()
    assert main(scan_args(plan_dir / "photos-1.npz", session)) == 0
    said = capsys.readouterr()
    # The closing hint is the command that reconstructs with the plan's method.
    hint = f"brdflab reconstruct {session} --corpus DIR --out F.binary  (footprint-fit"
    assert hint in said.out + said.err
    out = tmp_path / "rec.binary"
    args = ["reconstruct", str(session), "--corpus", str(corpus_dir), "--out", str(out)]
    code, res, err = run_json(capsys, args)
    assert code == 0, err
    assert res["method"] == "footprint-fit"
    est = merl.load(out)
    assert np.all(np.isfinite(est.values[:, est.grid.valid]))


def test_a_session_is_fitted_with_its_own_rigs_footprint_light_included(
    plan_dir, corpus_dir, tmp_path
):
    """The plan may come from another rig (a point light): the footprint the fit takes is the
    one of the rig that measured, whose light spreads the peak over more θh bins."""
    session = tmp_path / "s"
    assert main(scan_args(plan_dir / "photos-1.npz", session)) == 0
    info = json.loads((session / "session.json").read_text())
    info["bench"]["arm"]["diameter"] = 40.0  # as a scan on a rig with a 40 mm light writes it
    (session / "session.json").write_text(json.dumps(info))
    s = Session.open(session)
    c = corpus.load(corpus_dir)
    made = reconstruct_session(s, "footprint-fit", corpus=c)
    as_point = Bench(s.bench.camera, s.bench.sphere, dataclasses.replace(s.bench.arm, diameter=0))
    point = math.degrees(footprint_theta_h(as_point))
    wide = math.degrees(footprint_theta_h(s.bench))
    assert wide == pytest.approx(point + math.degrees(s.bench.arm.half_vector_blur))
    assert made.result.meta["footprint_theta_h_deg"] == pytest.approx(wide)
    assert s.plan.meta["footprint_theta_h_deg"] == pytest.approx(point, rel=0.01)


def test_kill_9_mid_scan_of_a_photo_plan_then_resume_gives_the_same_result(
    plan_dir, corpus_dir, truth, tmp_path, capsys
):
    plan = plan_dir / "photos-3.npz"
    material = ["--material", str(truth)]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    code, _, err = run_json(capsys, [*scan_args(plan, whole), *material])
    assert code == 0, err
    # The sample is named for its file (what the exports are named after), not "x.binary".
    assert Session.open(whole).info["material"]["name"] == truth.stem
    kill_after_photos([*scan_args(plan, killed), *material], killed, photos=1)
    assert 1 <= len(Session.open(killed).journal()) < 3  # as the kill left it
    code, _, err = run_json(capsys, [*scan_args(plan, killed), *material, "--resume"])
    assert code == 0, err
    tables = []
    for session in (whole, killed):
        out = tmp_path / f"{session.name}.binary"
        args = ["reconstruct", str(session), "--corpus", str(corpus_dir), "--out", str(out)]
        code, _, err = run_json(capsys, args)
        assert code == 0, err
        tables.append(merl.load(out))
    assert relative_rms(tables[1], tables[0]) < 0.05
    assert relative_rms(tables[1], merl.load(truth)) < 2 * relative_rms(tables[0], merl.load(truth))


def test_a_photo_plans_grazing_limit_is_what_its_scan_and_ideal_bin_by(
    corpus_dir, truth, tmp_path, capsys
):
    plan_dir = tmp_path / "plans"
    base = ["analyze", "--corpus", str(corpus_dir), "--out", str(plan_dir), "--rig", "sim-small"]
    base += ["--photos", "2", "--photo-step", "10", "--loo-materials", "4"]
    for bad in ("0", "1", "-0.1"):
        assert "--min-cos" in one_line_error(capsys, [*base, "--min-cos", bad])
    assert main([*base, "--min-cos", "0.1"]) == 0
    plan = plans.load(plan_dir / "photos-2.npz")
    assert plan.meta["min_cos"] == 0.1 and plan.meta["grazing_deg"] == pytest.approx(84.26, 0.01)
    # The scan bins by it: the same arm angles at the default limit give fewer samples.
    default = plan_dir / "default.npz"
    plan.meta["min_cos"] = 0.2
    plan.save(default)
    samples = {}
    for name, path in (("0.1", plan_dir / "photos-2.npz"), ("0.2", default)):
        session = tmp_path / f"s-{name}"
        code, _, err = run_json(capsys, [*scan_args(path, session)])
        assert code == 0, err
        opened = Session.open(session)
        assert opened.options.min_cos == float(name)
        samples[name] = opened.all_samples().bins.size
    assert samples["0.1"] > 1.02 * samples["0.2"]
    args = ["evaluate", "--truth", str(truth), "--plan", str(plan_dir / "photos-2.npz")]
    args += ["--rig", "sim-small", "--corpus", str(corpus_dir), "--json"]
    code, res, err = run_json(capsys, args[:-1])
    assert code == 0, err
    assert res["grazing_deg"] == pytest.approx(84.26, 0.01)


def test_plans_of_many_photos_reach_further_into_grazing_by_default():
    from app.cli.cmd_analyze import GRAZING_MANY, MANY_PHOTOS, grazing_limit
    from core.acquisition.binning import BinningOptions

    assert grazing_limit(MANY_PHOTOS, None) == GRAZING_MANY < BinningOptions.min_cos
    assert grazing_limit(MANY_PHOTOS - 1, None) == BinningOptions.min_cos
    assert grazing_limit(3, 0.15) == grazing_limit(20, 0.15) == 0.15
