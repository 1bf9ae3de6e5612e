"""Bench geometry: rays hit the sphere, normals and local directions agree with the light."""

from __future__ import annotations

import numpy as np
import pytest

from core.acquisition.bench import (
    LightArm,
    PinholeCamera,
    Sphere,
    light_terms,
    local_directions,
    nominal_bench,
    sphere_outline,
    sphere_outline_conic,
    sphere_pixels,
    tangent_frame,
)
from core.acquisition.sphere_render import render_sphere, to_image
from core.materials.models.registry import parse_spec

RADIUS = 12.7
DIST = 1000.0


@pytest.fixture
def bench():
    """The sim rig's nominal bench: sphere 25.4 mm at 1 m, 320×240, centred (cx, cy integers)."""
    return nominal_bench(
        sphere_diameter_mm=2 * RADIUS,
        camera_distance_mm=DIST,
        light_arm_radius_mm=600.0,
        light_arm_axis=(0.0, 1.0, 0.0),
        fx=8000.0,
        fy=8000.0,
        cx=160.0,
        cy=120.0,
        width=320,
        height=240,
    )


def oblique_camera() -> PinholeCamera:
    return PinholeCamera.look_at(
        (300.0, -200.0, -400.0),
        (10.0, 5.0, 20.0),
        fx=3000.0,
        fy=3100.0,
        cx=150.3,
        cy=110.7,
        width=300,
        height=220,
    )


def test_hits_lie_on_the_sphere_with_unit_normals_facing_the_camera(bench):
    for camera, sphere in (
        (bench.camera, bench.sphere),
        (oblique_camera(), Sphere(np.array([10.0, 5.0, 20.0]), 15.0)),
    ):
        hits = sphere_pixels(camera, sphere)
        assert len(hits.pixels) > 1000
        np.testing.assert_allclose(
            np.linalg.norm(hits.points - sphere.centre, axis=1), sphere.radius, rtol=1e-10
        )
        np.testing.assert_allclose(np.linalg.norm(hits.normals, axis=1), 1.0, rtol=1e-12)
        to_camera = camera.centre - hits.points
        assert np.all(np.sum(hits.normals * to_camera, axis=1) > 0)
        # Each hit projects back to its pixel centre.
        np.testing.assert_allclose(camera.project(hits.points), hits.pixels, atol=1e-6)


def test_bounding_box_shortcut_misses_no_pixel(bench):
    """Tracing every pixel finds exactly the same hits as the outline's bounding box."""
    camera, sphere = oblique_camera(), Sphere(np.array([10.0, 5.0, 20.0]), 15.0)
    hits = sphere_pixels(camera, sphere)
    d = camera.rays(camera.all_pixels().astype(float))
    oc = camera.centre - sphere.centre
    b = d @ oc
    disc = b * b - (oc @ oc - sphere.radius**2)
    assert np.count_nonzero(disc >= 0) == len(hits.pixels)


def test_centre_pixel_of_a_centred_sphere_sees_minus_view(bench):
    hits = sphere_pixels(bench.camera, bench.sphere)
    centre = np.flatnonzero((hits.pixels[:, 0] == 160) & (hits.pixels[:, 1] == 120))
    assert centre.size == 1
    np.testing.assert_allclose(hits.normals[centre[0]], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(hits.points[centre[0]], [0.0, 0.0, DIST - RADIUS], atol=1e-9)
    # Radius in pixels: the silhouette of a sphere is a hair wider than f·r/D.
    width = np.ptp(hits.pixels[hits.pixels[:, 1] == 120, 0]) + 1
    assert abs(width - 2 * 8000 * RADIUS / DIST) <= 2


def test_tangent_frame_is_orthonormal_right_handed(rng):
    n = rng.normal(size=(500, 3))
    n = np.vstack([n, [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0]]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t, b = tangent_frame(n)
    for v in (t, b):
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.sum(v * n, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, b), n, atol=1e-12)


def test_wi_dot_n_is_cos_theta_i_towards_the_light(bench):
    hits = sphere_pixels(bench.camera, bench.sphere)
    light = bench.arm.light_position(40.0)
    wi, wo = local_directions(hits.points, hits.normals, light, bench.camera.centre)
    terms = light_terms(hits.points, hits.normals, light, intensity=2.0)
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(wi[:, 2], terms.cos_theta_i, atol=1e-12)
    direct = light - hits.points
    np.testing.assert_allclose(terms.distance, np.linalg.norm(direct, axis=1))
    cos_world = np.sum(direct * hits.normals, axis=1) / terms.distance
    np.testing.assert_allclose(wi[:, 2], cos_world, atol=1e-12)
    assert np.all(wo[:, 2] > 0)  # every seen point faces the camera
    expected = 2.0 * np.maximum(cos_world, 0) / terms.distance**2
    np.testing.assert_allclose(terms.irradiance, expected)
    rgb = light_terms(hits.points, hits.normals, light, intensity=np.array([1.0, 2.0, 3.0]))
    assert rgb.irradiance.shape == (len(hits.points), 3)


def test_light_behind_the_sphere_lights_no_visible_pixel(bench):
    hits = sphere_pixels(bench.camera, bench.sphere)
    behind = bench.arm.light_position(180.0)
    assert behind[2] > bench.sphere.centre[2]
    terms = light_terms(hits.points, hits.normals, behind)
    assert np.all(terms.irradiance == 0)
    front = light_terms(hits.points, hits.normals, bench.arm.light_position(0.0))
    # The light towards the camera lights nearly all the camera sees: only a thin rim is
    # dark, since the light (600 mm) is closer than the camera (1 m) and sees a smaller cap.
    assert np.mean(front.irradiance > 0) > 0.95


def test_swapping_light_and_camera_swaps_wi_and_wo(bench):
    hits = sphere_pixels(bench.camera, bench.sphere)
    light = bench.arm.light_position(-25.0)
    cam = bench.camera.centre
    wi, wo = local_directions(hits.points, hits.normals, light, cam)
    wi2, wo2 = local_directions(hits.points, hits.normals, cam, light)
    np.testing.assert_array_equal(wi, wo2)
    np.testing.assert_array_equal(wo, wi2)
    # A reciprocal BRDF then gives the same value either way.
    ggx = parse_spec("ggx(roughness=0.3,fresnel=gold)")
    np.testing.assert_allclose(ggx.eval(wi, wo), ggx.eval(wi2, wo2), rtol=1e-12)


def test_arm_positions(bench):
    arm = bench.arm
    angles = np.array([0.0, 90.0, -90.0, 180.0, 37.0])
    pos = arm.light_position(angles)
    assert pos.shape == (5, 3)
    np.testing.assert_allclose(np.linalg.norm(pos - arm.pivot, axis=1), 600.0)
    np.testing.assert_allclose(
        pos[0], arm.pivot + np.array([0, 0, -600.0]), atol=1e-9
    )  # towards camera
    np.testing.assert_allclose(
        pos[1], arm.pivot + np.array([-600.0, 0, 0]), atol=1e-9
    )  # right-handed, y
    np.testing.assert_allclose((pos - arm.pivot) @ arm.axis, 0.0, atol=1e-9)  # in the plane
    # The angle at the sphere between light and camera equals the arm angle.
    to_cam = bench.camera.centre - arm.pivot
    cosines = (pos - arm.pivot) @ to_cam / (600.0 * np.linalg.norm(to_cam))
    np.testing.assert_allclose(np.degrees(np.arccos(cosines)), np.abs(angles), atol=1e-9)
    tilted = LightArm(100.0, np.array([0, 2.0, 0]), np.array([0.5, 1.0, -1.0]), np.zeros(3))
    np.testing.assert_allclose(tilted.zero, [np.sqrt(0.2), 0, -np.sqrt(0.8)])
    with pytest.raises(ValueError, match="parallel"):
        LightArm(100.0, np.array([0, 1.0, 0]), np.array([0, 3.0, 0]), np.zeros(3))


def test_outline_bounds_the_disk_and_fits_its_conic(bench):
    for camera, sphere in (
        (bench.camera, bench.sphere),
        (oblique_camera(), Sphere(np.array([10.0, 5.0, 20.0]), 15.0)),
    ):
        outline = sphere_outline(camera, sphere, n=720)
        mask = to_image(
            sphere_pixels(camera, sphere).pixels,
            np.ones(len(sphere_pixels(camera, sphere).pixels)),
            width=camera.width,
            height=camera.height,
        ).astype(bool)
        # The 3×3 pixels around each outline point hold both covered and uncovered ones.
        c, r = np.rint(outline).astype(int).T
        block = np.stack([mask[r + dr, c + dc] for dr in (-1, 0, 1) for dc in (-1, 0, 1)])
        assert np.all(block.any(axis=0)) and not np.any(block.all(axis=0))
        conic = sphere_outline_conic(camera, sphere)
        homog = np.column_stack([outline, np.ones(len(outline))])
        residual = np.einsum("ni,ij,nj->n", homog, conic, homog)
        centre_px = camera.project(sphere.centre[None])[0]
        at_centre = np.array([*centre_px, 1.0]) @ conic @ np.array([*centre_px, 1.0])
        assert at_centre < 0
        assert np.max(np.abs(residual)) < 1e-9 * abs(at_centre)


def test_render_white_lambert_is_rho_over_pi_times_irradiance(bench):
    light = bench.arm.light_position(30.0)
    white = parse_spec("lambert(albedo=0.9)")
    out = render_sphere(bench.camera, bench.sphere, light, white.eval, intensity=5.0)
    terms = light_terms(*sphere_pixels(bench.camera, bench.sphere)[1:], light, intensity=5.0)
    np.testing.assert_allclose(out.radiance, 0.9 / np.pi * terms.irradiance[:, None] * [1, 1, 1])
    assert np.count_nonzero(out.irradiance == 0) > 0  # the far side is in shadow


def test_inputs_are_checked():
    with pytest.raises(ValueError, match="orthonormal"):
        PinholeCamera(1.0, 1.0, 0, 0, 2, 2, rotation=np.ones((3, 3)))
    with pytest.raises(ValueError, match="radius"):
        Sphere(np.zeros(3), -1.0)
    cam = PinholeCamera(100.0, 100.0, 50, 50, 100, 100)
    with pytest.raises(ValueError, match="inside"):
        sphere_pixels(cam, Sphere(np.zeros(3), 5.0))
    # A sphere behind the camera is simply not seen.
    assert len(sphere_pixels(cam, Sphere(np.array([0, 0, -50.0]), 5.0)).pixels) == 0
