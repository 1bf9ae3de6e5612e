"""Bin filling: pixel → bin mapping, BRDF values, accumulators and the paper's trimmed mean."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from core.binning import (
    Accumulator,
    BinningOptions,
    Samples,
    SphereGeometry,
    brdf_samples,
    map_pixels,
    reference_calibration,
    trimmed_mean,
)
from core.coords import half_diff
from core.grid import MERL_GRID, Grid
from core.hdr import NoiseModel, binned_camera, hdr_from_raws
from core.models.lambert import Lambert
from core.radiometry import Calibration
from core.rig import Bench, local_directions, sphere_pixels
from core.sphere_render import render_sphere, to_image
from devices.cameras.sim_camera import SimCamera
from devices.config import load_rig


@pytest.fixture(scope="module")
def full_bench() -> Bench:
    return load_rig("sim").geometry.bench()


@pytest.fixture(scope="module")
def bench(full_bench) -> Bench:
    """The bench on the HDR images' 2×2-binned pixel grid."""
    return Bench(binned_camera(full_bench.camera), full_bench.sphere, full_bench.arm)


@pytest.mark.parametrize("grid", [MERL_GRID, Grid(16, 16, 32)], ids=str)
@pytest.mark.parametrize("angle", [12.0, 47.0, -95.0, 130.0])
def test_mapping_matches_the_reference_half_diff(bench, grid, angle):
    geo = SphereGeometry(bench)
    light = bench.arm.light_position(angle)
    got = map_pixels(geo, light, grid)
    assert len(got.bins) > 100
    hits = sphere_pixels(bench.camera, bench.sphere)
    by_flat = {tuple(p): i for i, p in enumerate(hits.pixels)}
    rows = np.array([by_flat[tuple(p)] for p in geo.pixels[got.pixel]])
    pts, nrm = hits.points[rows], hits.normals[rows]
    wi, wo = local_directions(pts, nrm, light, bench.camera.centre)
    th, _, td, pd = half_diff(wi, wo)
    want = grid.flat_index(*grid.index(th, td, pd))
    assert np.mean(want == got.bins) > 0.999  # float32 may flip a pixel on a bin edge
    assert np.all(wi[:, 2] > geo.options.min_cos - 1e-6)
    dist = np.linalg.norm(light - pts, axis=1)
    np.testing.assert_allclose(got.irradiance, wi[:, 2] / dist**2, rtol=1e-4)


def test_light_housing_hides_pixels_at_small_arm_angles(bench):
    geo = SphereGeometry(bench, options=BinningOptions(light_radius_mm=30.0))
    open_geo = SphereGeometry(bench, options=BinningOptions(light_radius_mm=0.0))
    light = bench.arm.light_position(0.5)
    assert len(map_pixels(geo, light, MERL_GRID).bins) == 0  # the light is in front of the lens
    assert len(map_pixels(open_geo, light, MERL_GRID).bins) > 1000
    far = bench.arm.light_position(30.0)
    assert len(map_pixels(geo, far, MERL_GRID).bins) == len(
        map_pixels(open_geo, far, MERL_GRID).bins
    )


def test_lambertian_render_bins_to_rho_over_pi_exactly(bench):
    """Geometry + radiometry: a perfect render of a white Lambertian sphere gives ρ/π."""
    rho, k = 0.8, np.array([2.0, 3.0, 5.0])
    cam = bench.camera
    light = bench.arm.light_position(35.0)
    out = render_sphere(cam, bench.sphere, light, Lambert(albedo=rho).eval)
    image = to_image(out.pixels, out.radiance * k, width=cam.width, height=cam.height)
    geo = SphereGeometry(bench)
    s = brdf_samples(image.astype(np.float32), geo, light, MERL_GRID, Calibration(k))
    assert len(s.bins) > 1000
    np.testing.assert_allclose(s.values, rho / np.pi, rtol=1e-4)


def test_lambertian_sphere_through_the_simulated_camera_gives_rho_over_pi(
    full_bench, bench, tmp_path
):
    """The whole chain on real DNGs: white reference → scale; grey sample → f = ρ/π per bin."""
    cam = SimCamera(full_bench, material="lambert(albedo=0.4)", reference_albedo=0.99, seed=3)
    view = {"now": "reference"}
    angle = {"now": 40.0}
    cam.link(arm_angle=lambda: angle["now"], view=lambda: view["now"])
    cam.connect()
    noise = NoiseModel.from_metadata(cam.metadata())
    geo = SphereGeometry(bench)
    ladder = (0.004, 0.016, 0.064, 0.25)

    def hdr(stem):
        frames = cam.capture_bracket(ladder, tmp_path, stem)
        return hdr_from_raws([f.path for f in frames], noise=noise).radiance

    ref = hdr("ref")
    cal = reference_calibration(ref, geo, bench.arm.light_position(40.0), albedo=0.99)
    assert max(cal.residuals["relative_mad"]) < 0.02
    view["now"] = "sample"
    grid = Grid(16, 16, 32)
    acc = Accumulator(grid)
    bins, vals = [], []
    for a in (30.0, 60.0, 90.0):
        angle["now"] = a
        s = brdf_samples(hdr(f"s{a:g}"), geo, bench.arm.light_position(a), grid, cal)
        acc.add(s)
        bins.append(s.bins)
        vals.append(s.values)
    mean, count = trimmed_mean(np.concatenate(bins), np.concatenate(vals), n_bins=grid.size)
    well = count >= 8
    assert well.sum() > 3 * 30
    rel = np.abs(mean[well] / (0.4 / np.pi) - 1)
    # Grazing pixels carry the mosaic's sub-pixel colour offsets (see BinningOptions).
    assert np.mean(rel < 0.03) > 0.99 and rel.max() < 0.08
    assert np.nanmedian(np.abs(acc.mean().reshape(3, -1)[well] / (0.4 / np.pi) - 1)) < 0.01


def test_trimmed_mean_drops_a_quarter_each_side_exactly():
    bins = np.array([5] * 8 + [2] * 3 + [7] * 4 + [1])
    vals = np.array([8, 1, 7, 2, 6, 3, 5, 4, 10, 100, 1, 0, 9, 1, 2, 3.0])  # by bin as above
    mean, count = trimmed_mean(bins, vals, n_bins=10)
    assert mean[5] == pytest.approx(4.5)  # 3, 4, 5, 6 of 1..8
    assert mean[2] == pytest.approx(37.0)  # three samples: floor(0.75) = 0 dropped
    assert mean[7] == pytest.approx(1.5)  # drops 0 and 9
    assert mean[1] == 3.0
    assert np.isnan(mean[0]) and count[0] == 0
    assert list(count[[5, 2, 7, 1]]) == [8, 3, 4, 1]


def test_trimmed_mean_matches_scipy_and_skips_nan(rng):
    bins = rng.integers(0, 40, 3000)
    vals = rng.lognormal(size=(3000, 3))
    vals[::17, 1] = np.nan
    mean, count = trimmed_mean(bins, vals, n_bins=50)
    for b in range(40):
        for c in range(3):
            x = vals[(bins == b), c]
            x = x[np.isfinite(x)]
            assert count[c, b] == x.size
            assert mean[c, b] == pytest.approx(stats.trim_mean(x, 0.25))


@pytest.mark.parametrize("size", [(4, 4, 8), (90, 90, 180)], ids=["dense-path", "sparse-path"])
def test_accumulator_running_mean_and_std(rng, size):
    grid = Grid(*size)
    acc = Accumulator(grid)
    bins = rng.integers(0, min(grid.size, 100), 2000)
    vals = rng.random((2000, 3)).astype(np.float32)
    vals[5, 2] = np.nan
    acc.add(Samples(bins[:1000], vals[:1000]))
    acc.add(Samples(bins[1000:], vals[1000:]))
    mean, std = acc.mean().reshape(3, -1), acc.std().reshape(3, -1)
    for b in (0, 7, 42):
        for c in range(3):
            x = vals[bins == b, c].astype(float)
            x = x[np.isfinite(x)]
            assert acc.count[c, b] == x.size
            assert mean[c, b] == pytest.approx(x.mean(), rel=1e-6)
            assert std[c, b] == pytest.approx(x.std(), rel=1e-4, abs=1e-7)
    assert np.isnan(mean[0, grid.size - 1])


def test_restricted_scan_keeps_only_the_plans_bins(bench):
    geo = SphereGeometry(bench)
    light = bench.arm.light_position(50.0)
    image = np.ones((bench.camera.height, bench.camera.width, 3), np.float32)
    everything = brdf_samples(image, geo, light, MERL_GRID, Calibration(np.ones(3)))
    keep = np.zeros(MERL_GRID.size, dtype=bool)
    keep[everything.bins[::7]] = True
    some = brdf_samples(image, geo, light, MERL_GRID, Calibration(np.ones(3)), keep_bins=keep)
    assert 0 < len(some.bins) < len(everything.bins)
    assert np.all(keep[some.bins])
    assert set(some.bins) == set(everything.bins[keep[everything.bins]])
