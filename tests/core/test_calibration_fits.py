"""Calibration from images of the simulated bench: outline, arm zero, ChArUco intrinsics."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from core.acquisition.bench import Bench, PinholeCamera
from core.acquisition.calibration.files import RigCalibration
from core.acquisition.calibration.fits import (
    adjusted_arm,
    detect_charuco,
    find_highlight,
    fit_arm_zero,
    fit_sphere_outline,
    intrinsics_from_charuco,
    sphere_from_outline,
)
from core.acquisition.hdr import bin_rgb, binned_camera, hdr_from_raws
from core.acquisition.radiometry import RadiometricScale
from core.errors import FormatError
from devices.cameras.charuco import CharucoSpec, facing_pose, render_charuco
from devices.cameras.sensor import cfa_colours
from devices.cameras.sim_camera import SimCamera
from devices.config import load_rig


@pytest.fixture(scope="module")
def bench() -> Bench:
    return load_rig("sim-small").geometry.bench()


def truth(camera: PinholeCamera, bench: Bench) -> tuple[np.ndarray, float]:
    s = camera.to_camera(bench.sphere.centre[None])[0]
    r = bench.sphere.radius
    radius_px = np.sqrt(camera.fx * camera.fy) * r / np.sqrt(s @ s - r * r)
    return camera.project(bench.sphere.centre[None])[0], float(radius_px)


@pytest.mark.parametrize("angle", [0.0, 40.0, -70.0])
def test_outline_fit_on_noise_free_mosaic_and_binned_rgb(bench, angle):
    cam = SimCamera(bench)
    cam.connect()
    mosaic = cam.radiance_mosaic(angle)
    for camera, image in [
        (bench.camera, mosaic),
        (binned_camera(bench.camera), bin_rgb(mosaic, cfa_colours("RGGB", 240, 320))),
    ]:
        fit = fit_sphere_outline(image, camera)
        centre, radius = truth(camera, bench)
        assert np.abs(fit.centre_px - centre).max() < 0.2
        assert abs(fit.radius_px / radius - 1) < 0.003
        assert fit.residual_px < 0.4
        sphere = sphere_from_outline(camera, fit.centre_px, fit.radius_px, bench.sphere.radius)
        # 0.1 % in apparent radius is 1 mm in distance at 1 m.
        assert np.abs(sphere.centre - bench.sphere.centre).max() < 3.0


def test_outline_fit_on_noisy_hdr_from_dng(bench, tmp_path):
    cam = SimCamera(bench, seed=3)
    cam.link(arm_angle=lambda: 40.0)
    cam.connect()
    frames = cam.capture_bracket([0.004, 0.032, 0.25], tmp_path, "hdr")
    hdr = hdr_from_raws([f.path for f in frames])
    camera = binned_camera(bench.camera)
    fit = fit_sphere_outline(hdr.radiance, camera)
    centre, radius = truth(camera, bench)
    assert np.abs(fit.centre_px - centre).max() < 0.2
    assert abs(fit.radius_px / radius - 1) < 0.003


def test_off_axis_sphere_outline_is_the_cone_not_the_ellipse(bench):
    camera = bench.camera
    moved = Bench(
        camera,
        type(bench.sphere)(bench.sphere.centre + np.array([3.0, 1.0, 0.0]), bench.sphere.radius),
        bench.arm,
    )
    cam = SimCamera(moved)
    cam.connect()
    fit = fit_sphere_outline(cam.radiance_mosaic(20.0), camera)
    centre, radius = truth(camera, moved)
    assert np.abs(fit.centre_px - centre).max() < 0.2
    assert abs(fit.radius_px / radius - 1) < 0.003


def test_arm_zero_offset_recovered_from_highlights(bench):
    true_arm = adjusted_arm(bench.arm, 2.0)
    cam = SimCamera(
        Bench(bench.camera, bench.sphere, true_arm), material="ggx(roughness=0.05,fresnel=gold)"
    )
    cam.connect()
    angles = [-60.0, -30.0, 15.0, 40.0, 70.0]
    outline = fit_sphere_outline(cam.radiance_mosaic(40.0), bench.camera)
    sphere = sphere_from_outline(
        bench.camera, outline.centre_px, outline.radius_px, bench.sphere.radius
    )
    highlights = np.array([find_highlight(cam.radiance_mosaic(a), outline) for a in angles])
    fit = fit_arm_zero(highlights, angles, bench.camera, sphere, bench.arm)
    assert abs(fit.zero_offset_deg - 2.0) < 0.1
    assert np.abs(fit.tilt_deg).max() < 0.1
    assert fit.residual_deg < 0.1
    only = fit_arm_zero(highlights, angles, bench.camera, sphere, bench.arm, fit_tilt=False)
    assert abs(only.zero_offset_deg - 2.0) < 0.1 and only.tilt_deg == (0.0, 0.0)


def test_arm_tilt_recovered(bench):
    true_arm = adjusted_arm(bench.arm, -1.0, (0.0, 1.5))
    cam = SimCamera(
        Bench(bench.camera, bench.sphere, true_arm), material="ggx(roughness=0.05,fresnel=gold)"
    )
    cam.connect()
    angles = [-70.0, -40.0, -15.0, 20.0, 45.0, 75.0]
    centre, radius = truth(bench.camera, bench)
    highlights = np.array(
        [find_highlight(cam.radiance_mosaic(a), (centre, radius)) for a in angles]
    )
    fit = fit_arm_zero(highlights, angles, bench.camera, bench.sphere, bench.arm, fit_tilt=True)
    assert abs(fit.zero_offset_deg + 1.0) < 0.1
    assert abs(fit.tilt_deg[1] - 1.5) < 0.2


def test_calibration_keeps_the_lights_size(bench):
    arm = dataclasses.replace(bench.arm, diameter=5.0)
    assert adjusted_arm(arm, 2.0, (0.5, -1.0)).diameter == 5.0
    calibration = RigCalibration(
        intrinsics=(bench.camera.fx, bench.camera.fy, bench.camera.cx, bench.camera.cy),
        sphere_centre_mm=tuple(bench.sphere.centre + 1.0),
        sphere_radius_mm=bench.sphere.radius,
        arm_zero_offset_deg=1.0,
    )
    calibrated = calibration.bench(Bench(bench.camera, bench.sphere, arm))
    assert calibrated.arm.diameter == 5.0
    np.testing.assert_allclose(calibrated.arm.pivot, bench.sphere.centre + 1.0)


def charuco_views(camera: PinholeCamera, spec: CharucoSpec, distance: float, shift: float):
    tilts = [(0, 0), (30, 0), (0, 30), (-25, 20), (20, -30), (-30, -15), (35, 25), (-15, 35)]
    offsets = [(0, 0), (20, 10), (-20, 10), (10, -15), (-10, -10), (15, 15), (-15, 5), (5, 20)]
    for tilt, off in zip(tilts, offsets, strict=True):
        rot, origin = facing_pose(
            camera,
            spec,
            distance_mm=distance,
            tilt_deg=tilt,
            offset_mm=tuple(o * shift for o in off),
        )
        yield rot, origin, render_charuco(camera, spec, rotation=rot, translation=origin)


def test_charuco_wide_angle_recovers_intrinsics():
    camera = PinholeCamera(420.0, 420.0, 322.3, 236.8, 640, 480)
    spec = CharucoSpec(squares_x=9, squares_y=7, square_mm=20.0, marker_mm=15.0)
    rng = np.random.default_rng(5)
    views = list(charuco_views(camera, spec, 300, 1.0))
    images = [img + rng.normal(0, 0.01, img.shape) for _, _, img in views]
    for (rot, origin, _), image in zip(views, images, strict=True):
        corners, ids = detect_charuco(image, spec.board())
        true_px = camera.project(spec.corners_mm() @ rot.T + origin)[ids]
        err = np.linalg.norm(corners - true_px, axis=1)
        assert np.sqrt(np.mean(err**2)) < 0.25 and err.max() < 1.0  # 0.6 px worst seen
    fit = intrinsics_from_charuco(images, spec.board())
    assert fit.rms_px < 0.5
    assert abs(fit.fx / camera.fx - 1) < 0.01 and abs(fit.fy / camera.fy - 1) < 0.01
    assert abs(fit.cx - camera.cx) < 2.0 and abs(fit.cy - camera.cy) < 2.0


def test_charuco_on_the_sim_rig_reprojects_but_fx_is_weak(bench):
    spec = CharucoSpec()
    images = [img for _, _, img in charuco_views(bench.camera, spec, 1000, 0.05)]
    fit = intrinsics_from_charuco(images, spec.board(), guess=bench.camera)
    assert fit.rms_px < 0.5
    assert abs(fit.fx / bench.camera.fx - 1) < 0.1


def test_rig_calibration_round_trips_through_json(bench):
    cal = RigCalibration(
        intrinsics=(8000.0, 8000.0, 159.5, 119.5),
        distortion=np.zeros(5),
        sphere_centre_mm=bench.sphere.centre,
        sphere_radius_mm=12.7,
        arm_zero_offset_deg=2.0,
        arm_tilt_deg=(0.1, -0.2),
        radiometry=RadiometricScale(np.array([1.0, 2.0, 3.0])),
        residuals={"outline_px": np.float64(0.2), "arm_deg": 0.04},
    )
    back = RigCalibration.from_dict(json.loads(json.dumps(cal.to_dict())))
    assert back.to_dict() == cal.to_dict()
    calibrated = back.bench(bench)
    np.testing.assert_allclose(
        calibrated.arm.light_position(0.0),
        adjusted_arm(bench.arm, 2.0, (0.1, -0.2)).light_position(0.0),
    )
    with pytest.raises(FormatError, match="schema"):
        RigCalibration.from_dict({**cal.to_dict(), "schema": 99})
    with pytest.raises(FormatError, match="bad rig calibration"):
        RigCalibration.from_dict({"schema": 1, "intrinsics": [1, 2]})
