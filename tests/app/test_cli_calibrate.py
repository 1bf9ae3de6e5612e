"""``brdflab calibrate``, ``scan --calibration`` (reuse, no re-measurement) and ``rebin``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli.main import main
from core.acquisition.session import Session

from ..files import digest
from .cli_run import run_json, scan_args


@pytest.fixture(scope="module")
def cal_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cal")
    out = folder / "cal.json"
    work = folder / "work"
    assert (
        main(
            ["calibrate", "--rig", "sim-small", "--out", str(out), "--work", str(work), "--instant"]
        )
        == 0
    )
    return out, work


def scan(capsys, plan, session, *more):
    return run_json(capsys, scan_args(plan, session, *more))


def test_calibrate_writes_the_file_and_reports_residuals(cal_file, capsys, tmp_path):
    out, work = cal_file
    data = json.loads(out.read_text())
    assert data["schema"] == 1 and data["rig"] == "sim-small"
    assert set(data["residuals"]) >= {"outline_px", "arm_deg", "radiometry_relative_mad"}
    # The unperturbed sim rig calibrates to its nominal geometry.
    assert abs(data["arm"]["zero_offset_deg"]) < 0.1
    assert np.abs(data["sphere"]["centre_mm"][:2]).max() < 0.05
    assert len(list((work / "hdr").glob("*.exr"))) == 9
    code, res, err = run_json(
        capsys, ["calibrate", "--rig", "sim-small", "--out", str(tmp_path / "c.json"), "--instant"]
    )
    assert code == 0, err
    assert res["calibration"]["rig"] == "sim-small" and res["work"] is None
    assert any(line.startswith("arm zero offset") for line in res["report"])
    capsys.readouterr()
    assert (
        main(["calibrate", "--rig", "sim-small", "--out", str(tmp_path / "c2.json"), "--instant"])
        == 0
    )
    lines = capsys.readouterr().out.splitlines()
    assert any("outline residual" in line for line in lines)
    assert any("radiometric scale" in line for line in lines)


def test_scan_reuses_a_calibration_without_measuring_it(cal_file, tiny_plan, tmp_path, capsys):
    out, _ = cal_file
    wanted = json.loads(out.read_text())
    first = tmp_path / "first"
    code, res, err = scan(capsys, tiny_plan, first, "--calibration", str(out))
    assert code == 0, err
    assert res["rig_calibration"] == wanted
    assert "not re-measured" in err

    def no_calibration_frames(folder):
        s = Session.open(folder)
        assert s.rig_calibration.to_dict() == wanted
        n = len(s.angles_deg)
        assert len(list((folder / "raw").glob("*.dng"))) == n * len(s.exposures_s)
        assert sorted(p.name for p in (folder / "hdr").iterdir()) == [
            f"a{i:04d}.exr" for i in range(n)
        ]

    no_calibration_frames(first)
    # A later session of the same rig reuses the first session's calibration.
    second = tmp_path / "second"
    code, res, err = scan(capsys, tiny_plan, second, "--calibration", str(first))
    assert code == 0, err
    no_calibration_frames(second)
    assert Session.open(second).bench.sphere.centre.tolist() == (
        Session.open(first).bench.sphere.centre.tolist()
    )


def test_another_rigs_calibration_is_refused(cal_file, tiny_plan, tmp_path, capsys):
    out, _ = cal_file
    other = tmp_path / "other.json"
    other.write_text(json.dumps({**json.loads(out.read_text()), "rig": "lab-2"}))
    code, _, err = scan(capsys, tiny_plan, tmp_path / "s", "--calibration", str(other))
    assert code == 2
    assert "rig 'lab-2', not 'sim-small'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such calibration file"),
        ("{oops", "not valid JSON"),
        (json.dumps({"schema": 42}), "unknown calibration schema 42"),
        (json.dumps({"schema": 1, "intrinsics": [1, 2]}), "bad rig calibration"),
    ],
)
def test_bad_calibration_files_are_one_line_errors(content, message, tiny_plan, tmp_path, capsys):
    path = tmp_path / "cal.json"
    if content is not None:
        path.write_text(content)
    for args in (
        [
            "scan",
            "--rig",
            "sim-small",
            "--plan",
            str(tiny_plan),
            "--session",
            str(tmp_path / "s"),
            "--instant",
        ],
        ["rebin", str(tmp_path), "--out", str(tmp_path / "r")],
    ):
        code, res, err = run_json(capsys, [*args, "--calibration", str(path)])
        assert code == 2 and message in res["error"], res
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "s").exists() and not (tmp_path / "r").exists()


def test_rebin_with_another_calibration(cal_file, tiny_plan, tmp_path, capsys):
    out, _ = cal_file
    session = tmp_path / "measured"
    code, _, err = scan(capsys, tiny_plan, session, "--calibration", str(out))
    assert code == 0, err
    before = digest(session)
    shifted = json.loads(out.read_text())
    shifted["arm"]["zero_offset_deg"] += 1.0
    other = tmp_path / "shifted.json"
    other.write_text(json.dumps(shifted))
    new = tmp_path / "rebinned"
    code, res, err = run_json(
        capsys, ["rebin", str(session), "--calibration", str(other), "--out", str(new)]
    )
    assert code == 0, err
    assert res["state"] == "finished" and res["angles"] == 5 and res["measured_bins"] > 50
    assert digest(session) == before  # the original is untouched
    with np.load(session / "bins.npz") as a, np.load(new / "bins.npz") as b:
        common, ia, ib = np.intersect1d(a["bins"], b["bins"], return_indices=True)
        assert common.size > 50
        assert not np.allclose(a["mean"][ia], b["mean"][ib], rtol=1e-3)
    assert Session.open(new).rig_calibration.arm_zero_offset_deg == pytest.approx(
        shifted["arm"]["zero_offset_deg"]
    )
    # It reconstructs like any session.
    code, res, err = run_json(
        capsys,
        ["reconstruct", str(new), "--method", "pullpush", "--out", str(tmp_path / "r.binary")],
    )
    assert code == 0, err
    # An existing target is refused in one line.
    code, res, err = run_json(
        capsys, ["rebin", str(session), "--calibration", str(other), "--out", str(new)]
    )
    assert code == 2 and "not an empty folder" in res["error"]


def test_scan_exposures_option(cal_file, tiny_plan, tmp_path, capsys):
    out, _ = cal_file
    for bad, message in (("0.1,x", "expected auto, ladder or seconds"), ("0,-1", "positive")):
        code, res, _ = scan(capsys, tiny_plan, tmp_path / "bad", "--exposures", bad)
        assert code == 2 and message in res["error"]
    assert not (tmp_path / "bad").exists()
    folder = tmp_path / "auto"
    code, _, err = scan(capsys, tiny_plan, folder, "--exposures", "auto", "--calibration", str(out))
    assert code == 0, err
    s = Session.open(folder)
    assert s.info["exposure_mode"] == "auto" and s.state == "finished"
    assert all(e["exposure_mode"] == "auto" for e in s.journal())
    fixed = tmp_path / "fixed"
    code, _, err = scan(
        capsys, tiny_plan, fixed, "--exposures", "0.004,0.032,0.25", "--calibration", str(out)
    )
    assert code == 0, err
    s = Session.open(fixed)
    assert s.exposures_s == [0.004, 0.032, 0.25] and "exposure_mode" not in s.info
    assert all(e["exposures_s"] == [0.004, 0.032, 0.25] for e in s.journal())


def test_runner_on_a_callers_link_reuses_without_capturing(tiny_plan, tmp_path):
    import dataclasses

    from app.rig_link import RigLink
    from app.scan_runner import open_calibration, open_scan
    from core.errors import ConfigError
    from devices.clock import FakeClock
    from devices.config import load_rig

    config = load_rig("sim-small").with_settings("camera", true_arm_zero_offset_deg=1.0)
    link = RigLink("sim-small", config=config, clock=FakeClock()).connect()
    try:
        with open_calibration(link, tmp_path / "work") as run:
            kinds = [type(ev).__name__ for ev in run]
        assert kinds[-1] == "Calibrated" and kinds.count("CalibrationImage") == 9
        cal = run.calibration
        assert cal.rig == "sim-small" and abs(cal.arm_zero_offset_deg - 1.0) < 0.1
        assert link.connected  # a caller's link is stopped, not closed
        other = dataclasses.replace(cal, rig="lab-2")
        with pytest.raises(ConfigError, match="rig 'lab-2', not 'sim-small'"):
            open_scan(link, tiny_plan, tmp_path / "refused", calibration=other)
        assert not (tmp_path / "refused").exists()
        frames_before = link.camera._frames
        with open_scan(link, tiny_plan, tmp_path / "s", calibration=cal) as scan_run:
            for _ in scan_run:
                pass
        s = scan_run.session
        # Only the scan's own brackets: no calibration frame was captured.
        assert link.camera._frames - frames_before == len(s.angles_deg) * len(s.exposures_s)
        assert Session.open(s.folder).rig_calibration.to_dict() == cal.to_dict()
    finally:
        link.close()


def _charuco_views(folder, n=8):
    """Raw DNG views of the default board, posed like a lab's hand-held set."""
    from devices.cameras.charuco import CharucoSpec, facing_pose
    from devices.config import load_rig

    camera = load_rig("sim-small").build("camera")
    spec = CharucoSpec()
    tilts = [(0, 0), (30, 0), (0, 30), (-25, 20), (20, -30), (-30, -15), (35, 25), (-15, 35)]
    offsets = [(0, 0), (1, 0.5), (-1, 0.5), (0.5, -0.75), (-0.5, -0.5), (0.75, 0.75), (-0.75, 0.25)]
    folder.mkdir()
    for i, (tilt, off) in enumerate(zip(tilts[:n], [*offsets, (0.25, 1)][:n], strict=True)):
        rot, origin = facing_pose(
            camera.bench.camera, spec, distance_mm=1000.0, tilt_deg=tilt, offset_mm=off
        )
        camera.capture_charuco(folder / f"board{i}.dng", rotation=rot, translation=origin)
    return folder


def test_charuco_views_give_the_intrinsics_of_the_calibration(tmp_path, capsys):
    views = _charuco_views(tmp_path / "views")
    out = tmp_path / "cal.json"
    code, result, err = run_json(
        capsys,
        [
            "calibrate",
            "--rig",
            "sim-small",
            "--out",
            str(out),
            "--instant",
            "--charuco",
            str(views),
        ],
    )
    assert code == 0, err
    cal = json.loads(out.read_text())
    assert cal["residuals"]["charuco_views"] == 8
    assert cal["residuals"]["charuco_rms_px"] < 1.0  # raw pixels
    fx, fy = cal["intrinsics"][:2]
    # fx = 8000 px at 320 px width (binned to 160): the board's pose absorbs much of fx
    # (core.acquisition.calibration.fits notes; the fit's accuracy is tested on a wide-angle camera
    # in tests/core/test_calibration.py). Here: the plumbing, raw-grid units, the report.
    assert abs(fx / 8000 - 1) < 0.25 and abs(fy / fx - 1) < 0.05
    assert any("ChArUco reprojection" in line for line in result["report"])
    # The rest of the calibration still ran on those intrinsics.
    assert "outline_px" in cal["residuals"] and "arm_deg" in cal["residuals"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--charuco", "{tmp}/none"], "no such folder of ChArUco views"),
        (["--charuco", "{tmp}"], "no .dng board views"),
        (["--charuco", "{tmp}", "--board", "7x5:3:4"], "--board '7x5:3:4': expected"),
        (["--charuco", "{tmp}", "--intrinsics", "x.json"], "not allowed with argument"),
    ],
)
def test_bad_charuco_requests_are_one_line(tmp_path, capsys, args, message):
    (tmp_path / "empty").mkdir()
    args = [a.replace("{tmp}", str(tmp_path / "empty")) for a in args]
    code, _, err = run_json(
        capsys, ["calibrate", "--rig", "sim-small", "--out", str(tmp_path / "c.json"), *args]
    )
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_an_abort_while_planning_leaves_nothing_and_closes_the_rig(tiny_plan, tmp_path):
    from app.scan_runner import open_scan
    from devices.clock import FakeClock

    class Aborted(Exception):
        pass

    seen = []

    def progress(what, done, total):
        seen.append((what, done, total))
        if done == 10:
            raise Aborted

    with pytest.raises(Aborted):
        open_scan("sim-small", tiny_plan, tmp_path / "s", clock=FakeClock(), progress=progress)
    assert seen[-1] == ("planning arm angles", 10, seen[0][2]) and seen[0][2] > 100
    # Calibrated, then stopped before the session was created: no folder, no staging left.
    assert list(tmp_path.iterdir()) == []
