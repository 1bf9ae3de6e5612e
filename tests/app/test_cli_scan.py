"""``brdflab scan`` and ``brdflab reconstruct`` end to end on the simulated rig.

A tiny plan (151 bins of a 16×16×32 grid that five arm angles cover) and ``--instant`` (the
simulators on a fake clock) keep each scan to a few seconds: real DNG files, rawpy, EXR,
bins, sessions on disk.
"""

from __future__ import annotations

import shlex
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from app.cli import cmd_reconstruct, output
from app.cli.main import main
from core import merl, plans
from core.acquisition.calibration.files import RigCalibration, write_calibration
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.session import Session, measured_table
from core.materials.models.registry import parse_spec
from core.tabulate import tabulate
from devices.clock import FakeClock
from devices.config import load_rig
from devices.sim.stage import StageSimulator
from devices.sim.turntable import TurntableSimulator

from ..live_rig import (
    FastClock,
    FaultyTurntable,
    on_driver_sleep,
    rig_file,
    stage_keys,
    stop_writes,
    turntable_keys,
)
from . import sim_plan
from .cli_run import kill_after_photos, run_json, scan_args

GRID = sim_plan.GRID
MATERIAL = "ggx(roughness=0.2,fresnel=gold)"  # the sim rig's default sample
#: Measured bins (trimmed means over the sphere pixels in a bin) against the tabulated truth
#: (the model at the bin): the coarse grid's bins are wide, so single bins differ by up to
#: ~1.35× either way on this specular material; the median is within a few per cent.
BIN_FACTOR = 1.5


@pytest.fixture(scope="module")
def truth():
    return tabulate(parse_spec(MATERIAL).eval, GRID, name="gold")


@pytest.fixture(scope="module")
def scanned(tiny_plan, tmp_path_factory):
    """One uninterrupted scan of the tiny plan (shared: it is the reference for resumes)."""
    folder = tmp_path_factory.mktemp("scan") / "whole"
    assert main(scan_args(tiny_plan, folder)) == 0
    return folder


def test_scan_writes_the_session_and_reconstruct_reads_it(
    scanned, tiny_plan, truth, tmp_path, capsys
):
    names = {p.name for p in scanned.iterdir()}
    assert {"session.json", "journal.jsonl", "raw", "hdr", "samples", "bins.npz"} <= names
    s = Session.open(scanned)
    n = len(s.angles_deg)
    assert s.state == "finished" and len(s.journal()) == n == 5
    assert len(list((scanned / "hdr").glob("a*.exr"))) == n
    assert (scanned / "hdr" / "reference.exr").is_file() and s.calibration is not None
    assert len(list((scanned / "raw").glob("a*.dng"))) == n * len(s.exposures_s)

    out = tmp_path / "rec.binary"
    code, res, _ = run_json(
        capsys, ["reconstruct", str(scanned), "--method", "pullpush", "--out", str(out)]
    )
    assert code == 0 and res["measured_bins"] > 100
    rec = merl.load(out)
    assert rec.grid == GRID
    assert (scanned / "reconstructions" / "pullpush.binary").is_file()
    measured = np.isfinite(measured_table(s).values)
    got, want = rec.values[measured], truth.values[measured]
    assert np.all(np.isfinite(got))
    ratio = got / want
    # Every bin the photos saw is measured, the plan's and the rest; the rest include bins a
    # photo grazes with a pixel or two at a corner of a wide coarse bin: those stray further.
    inside = (ratio > 1 / BIN_FACTOR) & (ratio < BIN_FACTOR)
    assert np.mean(inside) > 0.95, np.mean(inside)
    assert abs(np.median(ratio) - 1) < 0.1
    planned = measured & s.plan.channel_mask()
    assert planned.sum() == 3 * np.unique(s.plan.bins).size < measured.sum() / 3
    ratio = rec.values[planned] / truth.values[planned]
    assert np.all((ratio > 1 / BIN_FACTOR) & (ratio < BIN_FACTOR)), ratio.min()
    # The built-in dense plan is taken on the session's grid (it used to be MERL's).
    code, res, err = run_json(
        capsys,
        ["reconstruct", str(scanned), "--method", "pullpush", "--plan", "dense", "--out", str(out)],
    )
    assert code == 0, err
    np.testing.assert_array_equal(merl.load(out).values, rec.values)
    # Without --method: the plan's method, and pull-push for a plan made for none (this one).
    code, res, err = run_json(capsys, ["reconstruct", str(scanned), "--out", str(out)])
    assert code == 0 and res["method"] == "pullpush", err
    np.testing.assert_array_equal(merl.load(out).values, rec.values)


def test_reconstruct_defaults_to_the_method_the_plan_was_made_for():
    made_for = {m: plans.Plan("p", m, GRID, [0]) for m in ("cwb", "lincomb", "pca", "test")}
    assert {m: cmd_reconstruct.default_method(p) for m, p in made_for.items()} == {
        "cwb": "cwb",
        "lincomb": "lincomb",
        "pca": "pca",
        "test": "pullpush",
    }


def test_json_summary_of_a_scan(tiny_plan, tmp_path, capsys):
    code, res, err = run_json(capsys, scan_args(tiny_plan, tmp_path / "s"))
    assert code == 0, err
    assert res["state"] == "finished" and res["done"] == res["angles"] == 5
    assert res["schedule"]["covered"] == res["schedule"]["plan_bins"] == res["plan_bins_measured"]
    assert (
        res["plan_bins"] == res["plan_bins_measured"] and res["measured_bins"] >= res["plan_bins"]
    )
    assert len(res["calibration"]) == 3


def test_ctrl_c_pauses_and_resume_gives_the_same_bins(
    scanned, tiny_plan, tmp_path, capsys, monkeypatch
):
    folder = tmp_path / "parts"
    real = output.Output.progress

    def interrupt(self, done, total, what="", **k):
        real(self, done, total, what, **k)
        if done >= 2 and what.startswith("scan"):
            raise KeyboardInterrupt  # Ctrl-C after the second arm angle (not while planning)

    monkeypatch.setattr(output.Output, "progress", interrupt)
    capsys.readouterr()
    assert main(scan_args(tiny_plan, folder)) == 130
    err = capsys.readouterr().err
    assert "paused after 2 of 5 arm angles" in err and "--resume" in err
    assert "brdflab: sent stop to the turntable and the stage\n" in err  # and says so
    s = Session.open(folder)
    assert s.state == "paused" and len(s.journal()) == 2
    monkeypatch.setattr(output.Output, "progress", real)

    code, res, err = run_json(capsys, scan_args(tiny_plan, folder, "--resume"))
    assert code == 0, err
    assert res["resumed"] and res["done_before"] == 2 and res["measured_here"] == 3
    a, b = measured_table(Session.open(scanned)), measured_table(Session.open(folder))
    np.testing.assert_array_equal(np.isfinite(a.values), np.isfinite(b.values))
    m = np.isfinite(a.values)
    rel = np.abs(b.values[m] / a.values[m] - 1)
    # Up to noise: the resumed scan's sensor noise differs for the redone angles.
    assert np.median(rel) < 0.01 and rel.max() < 0.1


def test_kill_9_then_resume_finishes_a_consistent_session(scanned, tiny_plan, tmp_path):
    folder = tmp_path / "killed"
    kill_after_photos(scan_args(tiny_plan, folder), folder)
    s = Session.open(folder)
    assert s.state == "scanning" and 1 <= len(s.journal()) < 5  # as the kill left it
    assert main(scan_args(tiny_plan, folder, "--resume")) == 0
    s = Session.open(folder)
    assert s.state == "finished"
    assert sorted(s.finished()) == list(range(5))
    for entry in s.journal():
        s.read_samples(entry)  # every file the journal names is whole
    a, b = measured_table(Session.open(scanned)), measured_table(s)
    np.testing.assert_array_equal(np.isfinite(a.values), np.isfinite(b.values))


def one_line_error(capsys, args) -> str:
    capsys.readouterr()
    code = main(args)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("brdflab: error: "), err
    return err


def test_bad_requests_are_one_line_errors(scanned, tiny_plan, tmp_path, capsys):
    err = one_line_error(
        capsys, scan_args("no-such-plan", tmp_path / "a", "--plans", str(tmp_path))
    )
    assert "no plan named 'no-such-plan'" in err
    err = one_line_error(capsys, scan_args(tiny_plan, scanned))
    assert "finished" in err
    other = tmp_path / "other.npz"
    plans.Plan("other", "test", GRID, plans.load(tiny_plan).bins[::2]).save(other)
    err = one_line_error(capsys, scan_args(other, scanned, "--resume"))
    assert "not this session's plan" in err
    err = one_line_error(capsys, scan_args(tiny_plan, tmp_path / "none", "--resume"))
    assert "no session to resume" in err
    err = one_line_error(
        capsys,
        ["reconstruct", str(tmp_path), "--method", "pullpush", "--out", str(tmp_path / "x.binary")],
    )
    assert "not a brdflab session" in err


def test_an_unfinished_session_needs_resume(tiny_plan, tmp_path, capsys):
    folder = tmp_path / "s"
    Session.create(
        folder,
        bench=load_rig("sim-small").geometry.bench(),
        plan=plans.load(tiny_plan),
        angles_deg=[-22.0],
        exposures_s=[0.01],
    )
    err = one_line_error(capsys, scan_args(tiny_plan, folder))
    assert "add --resume" in err


def test_min_gain_stops_the_plan_early_and_says_what_is_short(tiny_plan, tmp_path, capsys):
    code, res, err = run_json(capsys, scan_args(tiny_plan, tmp_path / "s", "--min-gain", "60"))
    assert code == 0, err
    est = res["schedule"]
    assert est["min_gain"] == 60 and 1 <= res["angles"] < 5  # the full cover takes five
    assert est["short"] > 0 and res["done"] == res["angles"]


def test_bad_planner_options_are_refused_before_the_rig_is_used(tiny_plan, tmp_path, capsys):
    for option in ("--min-gain", "--min-samples"):
        err = one_line_error(capsys, scan_args(tiny_plan, tmp_path / "s", option, "0"))
        assert f"{option[2:].replace('-', '_')} must be a whole number of at least 1" in err
        assert not (tmp_path / "s").exists()


# -- a rig file whose simulators the test runs (and breaks) --------------------------------------


@pytest.fixture(scope="module")
def calibration_file(tmp_path_factory):
    """The sim rig's nominal geometry as a calibration file: ``--calibration`` skips the
    calibration's photos (the scans below are about their devices)."""
    geometry = load_rig("sim-small").geometry
    cam, bench = geometry.camera, geometry.bench()
    cal = RigCalibration(
        intrinsics=(cam.fx, cam.fy, cam.cx, cam.cy),
        sphere_centre_mm=tuple(bench.sphere.centre),
        sphere_radius_mm=bench.sphere.radius,
        radiometry=RadiometricScale(np.ones(3), residuals={"uncalibrated": True}),
        residuals={"uncalibrated": True},
        rig="sim-small",
    )
    return write_calibration(tmp_path_factory.mktemp("cal") / "calibration.json", cal)


@pytest.fixture
def live(tmp_path):
    """Turntable and stage simulators on a fast clock, and a rig file (``--rig FILE``, the
    drivers on the wall clock) that reaches them."""
    clock = FastClock()
    with (
        FaultyTurntable(clock=clock) as turntable,
        StageSimulator(clock=clock, pty=True, port=None) as stage,
    ):
        rig = rig_file(
            tmp_path / "rig.toml",
            turntable=turntable_keys(turntable),
            stage=stage_keys(stage.pty_path),
        )
        yield SimpleNamespace(clock=clock, turntable=turntable, stage=stage, rig=rig)


PAUSED_AFTER_ONE = "brdflab: scan paused by a device failure after 1 of 5 arm angles; resume with:"


def live_scan(live, plan, session, *more):
    """``brdflab scan`` on the live rig file."""
    args = ["scan", "--rig", live.rig, "--plan", plan, "--session", session, *more]
    return [str(a) for a in args]


def test_instant_is_refused_on_a_rig_that_is_not_simulated(tiny_plan, tmp_path, capsys):
    rig = rig_file(tmp_path / "lab.toml")
    args = ["--rig", str(rig), "--instant"]
    err = one_line_error(
        capsys, ["scan", *args, "--plan", str(tiny_plan), "--session", str(tmp_path / "s")]
    )
    assert "--instant is for the simulated rigs (--rig sim, sim-small, sim-light) only" in err
    assert "lab.toml" in err
    err = one_line_error(capsys, ["calibrate", *args, "--out", str(tmp_path / "c.json")])
    assert "--instant is for the simulated rig" in err
    assert not (tmp_path / "s").exists()


def scan_failure(capsys, args):
    """Run a scan that must fail: (stderr lines after the setup's, the resume command)."""
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = err.split("\n\n")[-1].strip().splitlines()  # after the planner's progress
    resume = [line.strip() for line in lines if line.startswith("  brdflab scan")]
    return lines, resume


def test_a_drive_alarm_mid_scan_stops_the_rig_and_says_how_to_resume(
    live, tiny_plan, calibration_file, tmp_path, capsys
):
    folder = tmp_path / "s"
    live.turntable.on_move[2] = lambda: live.turntable.raise_alarm(17)
    lines, resume = scan_failure(
        capsys, live_scan(live, tiny_plan, folder, "--calibration", calibration_file)
    )
    assert lines[0] == "brdflab: sent stop to the turntable and the stage"
    assert lines[1] == PAUSED_AFTER_ONE
    want = ["brdflab", "scan", "--rig", str(live.rig), "--session", str(folder), "--resume"]
    assert resume == [shlex.join(want)]
    assert lines[-1].startswith("brdflab: error: turntable: drive alarm 17 at ")
    assert len(lines) == 4
    assert stop_writes(live.turntable) >= 1 and "/1 stop" in live.stage.received
    s = Session.open(folder)
    assert s.state == "paused" and len(s.journal()) == 1
    # Reset the alarm from the command line, then the printed command finishes the scan.
    assert main(["device", "turntable", "reset", "--rig", str(live.rig)]) == 0
    assert not live.turntable.axis.alarm
    assert main(shlex.split(resume[0])[1:]) == 0
    s = Session.open(folder)
    assert s.state == "finished" and sorted(s.finished()) == list(range(5))


def test_turntable_server_gone_mid_scan_is_one_error_line_and_the_resume_command(
    live, tiny_plan, calibration_file, tmp_path, capsys
):
    folder = tmp_path / "s"
    stopper = threading.Thread(target=live.turntable.stop)

    def vanish() -> None:  # the move never ends, and the server goes away under it
        live.clock.freeze()
        stopper.start()

    live.turntable.on_move[2] = vanish
    try:
        lines, resume = scan_failure(
            capsys, live_scan(live, tiny_plan, folder, "--calibration", calibration_file)
        )
    finally:
        stopper.join(10)
    stopped = "brdflab: sent stop to the stage; could not send stop to the turntable (link to "
    assert lines[0].startswith(stopped + "127.0.0.1:")
    assert lines[0].endswith("): make sure it is not moving")
    assert lines[1] == PAUSED_AFTER_ONE
    assert len(resume) == 1 and resume[0].endswith(f"--session {folder} --resume")
    assert lines[-1].startswith("brdflab: error: turntable: link to 127.0.0.1:")
    assert "reconnect(s) failed" in lines[-1] and len(lines) == 4
    assert Session.open(folder).state == "paused"


def test_stage_unplugged_while_the_scan_calibrates_is_one_error_line(
    tiny_plan, tmp_path, capsys, monkeypatch
):
    """The stage moves first when the scan calibrates (to the sample's position): pulled
    then, the scan ends with one error line and says the rig was stopped; no session yet."""
    with (
        TurntableSimulator(clock=FakeClock()) as turntable,
        StageSimulator(clock=FakeClock(), pty=True, port=None) as stage,  # frozen: never there
    ):
        rig = rig_file(
            tmp_path / "rig.toml",
            turntable=turntable_keys(turntable),
            stage=stage_keys(stage.pty_path),
            geometry={"stage_sample_mm": 10.0},
        )
        on_driver_sleep(monkeypatch)(stage.unplug)
        folder = tmp_path / "s"
        capsys.readouterr()
        args = ["scan", "--rig", rig, "--plan", tiny_plan, "--session", folder]
        assert main([str(a) for a in args]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and "/1 1 move abs 200000" in stage.received
        lines = err.strip().splitlines()
        assert lines[-2].startswith(
            "stopping the rig: sent stop to the turntable; could not send stop to the stage"
        )
        assert lines[-1].startswith(f"brdflab: error: stage: link to {stage.pty_path} failed: ")
        assert stop_writes(turntable) == 1
        assert not folder.exists()
