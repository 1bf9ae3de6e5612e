"""The calibration procedure on a perturbed simulated rig: it finds what the rig file omits."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.acquisition.calibration.files import RigCalibration, read_calibration, write_calibration
from core.acquisition.calibration.procedure import (
    Calibrated,
    CalibrationError,
    CalibrationImage,
    calibrate,
    residual_lines,
    run_calibration,
)
from core.acquisition.protocols import DeviceError, ScanDevices
from core.errors import ConfigError, FormatError
from core.progress import Progress
from devices.cameras.sim_camera import true_bench
from devices.config import load_rig

from .calib_rig import LADDER, REFERENCE_MM, SAMPLE_MM, TRUTH, perturbed_devices


@pytest.fixture(scope="module")
def nominal():
    return load_rig("sim-small").geometry.bench()


@pytest.fixture(scope="module")
def measured(nominal, tmp_path_factory):
    """One calibration of the perturbed rig (noisy sensor): its events and the true bench."""
    work = tmp_path_factory.mktemp("cal")
    with perturbed_devices() as dev:
        events = list(
            calibrate(
                dev,
                nominal,
                directory=work,
                exposures_s=LADDER,
                albedo=0.99,
                reference_mm=REFERENCE_MM,
                sample_mm=SAMPLE_MM,
            )
        )
        truth = dev.camera.bench
        responsivity = dev.camera.responsivity
        stage_moves = list(dev.stage.moves)
    return events, truth, responsivity, work, stage_moves


def test_recovers_the_perturbed_sphere_arm_and_scale(measured):
    events, truth, responsivity, _, _ = measured
    cal = events[-1].calibration
    # Lateral centre from the outline direction: ~0.01 mm measured; distance from the
    # apparent radius: ~0.3 mm (0.03 % of the radius).
    d = np.asarray(cal.sphere_centre_mm) - truth.sphere.centre
    assert np.abs(d[:2]).max() < 0.05 and abs(d[2]) < 1.0, d
    # Arm: 1.47° for 1.5°, tilt (0.49°, −0.80°) for (0.5°, −0.8°) measured.
    assert abs(cal.arm_zero_offset_deg - TRUTH["true_arm_zero_offset_deg"]) < 0.1
    np.testing.assert_allclose(cal.arm_tilt_deg, TRUTH["true_arm_tilt_deg"], atol=0.1)
    # The calibrated light matches the true light to a fraction of a degree at any angle.
    bench = cal.bench(load_rig("sim-small").geometry.bench())
    for angle in (-60.0, 0.0, 30.0, 90.0, 150.0):
        got = bench.arm.light_position(angle) - truth.sphere.centre
        want = truth.arm.light_position(angle) - truth.sphere.centre
        cos = got @ want / np.linalg.norm(got) / np.linalg.norm(want)
        assert np.degrees(np.arccos(min(1.0, cos))) < 0.1
    # Radiometric scale: the camera's responsivity (signal/s per unit radiance) within 1 %.
    np.testing.assert_allclose(cal.radiometry.scale, responsivity, rtol=0.01)
    assert cal.residuals["outline_px"] < 0.4
    assert cal.residuals["arm_deg"] < 0.5  # a rough (0.2) lobe: ~0.45°
    assert max(cal.radiometry.residuals["relative_mad"]) < 0.02


def test_events_views_and_files(measured):
    events, _, _, work, stage_moves = measured
    images = [e for e in events if isinstance(e, CalibrationImage)]
    assert [e.step for e in images] == ["sphere"] * 2 + ["highlight"] * 6 + ["reference"]
    assert [e.angle_deg for e in images[:2]] == [20.0, -20.0]
    for e in images:
        assert e.image.shape == (120, 160, 3) and e.image.dtype == np.float32
        assert (e.outline is not None) == (e.step == "sphere")
        assert (e.highlight_px is not None) == (e.step == "highlight")
    # The highlight moves across the disk as the arm turns (left to right in u).
    u = [e.highlight_px[0] for e in images if e.step == "highlight"]
    assert np.all(np.diff(u) > 0) or np.all(np.diff(u) < 0)
    progress = [e for e in events if isinstance(e, Progress)]
    assert [p.done for p in progress] == sorted(p.done for p in progress)
    assert progress[-1].done == progress[-1].total == 9
    assert isinstance(events[-1], Calibrated)
    assert len(list((work / "raw").glob("*.dng"))) == 9 * len(LADDER)
    assert {p.stem for p in (work / "hdr").glob("*.exr")} == {
        "cal_sphere_a",
        "cal_sphere_b",
        *(f"cal_highlight_{i:02d}" for i in range(6)),
        "reference",
    }
    assert stage_moves == [SAMPLE_MM, REFERENCE_MM, SAMPLE_MM]  # back to the sample


def test_residual_lines_and_the_file_round_trip(measured, tmp_path):
    cal = measured[0][-1].calibration
    lines = residual_lines(cal)
    assert len(lines) == 4 and "outline residual" in lines[1] and "residual" in lines[2]
    assert "WARNING" not in " ".join(lines)
    path = write_calibration(tmp_path / "cal.json", cal)
    back = read_calibration(path)
    assert back.to_dict() == cal.to_dict()
    warn = RigCalibration(intrinsics=cal.intrinsics, residuals={"outline_px": 2.0, "arm_deg": 1.0})
    assert sum("WARNING" in line for line in residual_lines(warn)) == 2


def test_bad_calibration_files_are_one_line_errors(tmp_path):
    with pytest.raises(FormatError, match="no such calibration file"):
        read_calibration(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(FormatError, match="not valid JSON"):
        read_calibration(bad)
    bad.write_text(json.dumps({"schema": 7, "intrinsics": [1, 1, 0, 0]}))
    with pytest.raises(FormatError, match="unknown calibration schema 7"):
        read_calibration(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(FormatError, match="not a rig calibration"):
        read_calibration(bad)
    with pytest.raises(FormatError, match=r"no session\.json"):
        read_calibration(tmp_path)


def test_unperturbed_rig_calibrates_to_nominal_without_a_stage(nominal, tmp_path):
    truth = {k: [0.0] * len(v) if isinstance(v, list) else 0.0 for k, v in TRUTH.items()}
    with perturbed_devices(truth=truth, quiet=True) as dev:
        devices = ScanDevices(dev.turntable, dev.camera)  # no stage: no white reference
        cal = run_calibration(calibrate(devices, nominal, directory=tmp_path, exposures_s=LADDER))
    assert abs(cal.arm_zero_offset_deg) < 0.05 and np.abs(cal.arm_tilt_deg).max() < 0.05
    assert np.abs(np.asarray(cal.sphere_centre_mm) - nominal.sphere.centre).max() < 0.5
    assert cal.radiometry.scale.tolist() == [1, 1, 1] and cal.residuals["uncalibrated"]
    assert "uncalibrated" in residual_lines(cal)[-1]


def test_bad_requests_fail_before_any_frame(nominal, tmp_path):
    class NoDevice:
        def __getattr__(self, name):
            raise AssertionError(f"touched the device ({name})")

    dev = ScanDevices(NoDevice(), NoDevice())
    with pytest.raises(ConfigError, match="at least two arm angles"):
        next(calibrate(dev, nominal, directory=tmp_path, exposures_s=LADDER, arm_angles_deg=[5]))
    with pytest.raises(ConfigError, match="needs the stage"):
        next(calibrate(dev, nominal, directory=tmp_path, exposures_s=LADDER, reference_mm=90.0))
    dev = ScanDevices(NoDevice(), NoDevice(), stage=NoDevice())
    with pytest.raises(ConfigError, match="albedo"):
        next(calibrate(dev, nominal, directory=tmp_path, exposures_s=LADDER, reference_mm=90.0))


def test_true_bench_moves_sphere_and_pivot(nominal):
    tb = true_bench(nominal, arm_zero_offset_deg=2.0, sphere_offset_mm=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(tb.sphere.centre, nominal.sphere.centre + np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(tb.arm.pivot, tb.sphere.centre)
    assert true_bench(nominal).sphere.centre.tolist() == nominal.sphere.centre.tolist()


@pytest.mark.parametrize(
    ("failure", "moved_back"),
    [(KeyboardInterrupt, False), (DeviceError, False), (CalibrationError, True)],
)
def test_the_reference_goes_back_out_of_view_unless_the_axes_must_stop(
    nominal, tmp_path, failure, moved_back
):
    """After a device error or Ctrl-C the caller stops the axes: no stage move holds that up.
    After an error of the procedure itself the sample goes back in view for the next scan."""
    with perturbed_devices() as dev:
        shoot = dev.camera.capture_bracket

        def failing(*args, **kwargs):
            if dev.stage.position() == REFERENCE_MM:
                raise failure("at the reference")
            return shoot(*args, **kwargs)

        dev.camera.capture_bracket = failing
        with pytest.raises(failure):
            for _ in calibrate(
                dev,
                nominal,
                directory=tmp_path,
                exposures_s=LADDER,
                albedo=0.99,
                reference_mm=REFERENCE_MM,
                sample_mm=SAMPLE_MM,
            ):
                pass
        want = [SAMPLE_MM, REFERENCE_MM, *([SAMPLE_MM] if moved_back else [])]
        assert dev.stage.moves == want
