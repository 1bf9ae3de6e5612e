"""Bin filling: pixel → bin mapping, BRDF values, accumulators and the paper's trimmed mean."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
from scipy import stats

from core.acquisition.bench import Bench, local_directions, nominal_bench, sphere_pixels
from core.acquisition.binning import (
    Accumulator,
    BinningOptions,
    Samples,
    SphereGeometry,
    brdf_samples,
    map_pixels,
    reference_calibration,
    trimmed_mean,
)
from core.acquisition.hdr import NoiseModel, binned_camera, hdr_from_raws
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.sphere_render import render_sphere, to_image
from core.coords import from_half_diff, half_diff
from core.grid import MERL_GRID, Grid
from core.materials.models.lambert import Lambert
from devices.cameras.sim_camera import SimCamera
from devices.config import load_rig


@pytest.fixture(scope="module")
def full_bench() -> Bench:
    return load_rig("sim-small").geometry.bench()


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
    s = brdf_samples(image.astype(np.float32), geo, light, MERL_GRID, RadiometricScale(k))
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
    everything = brdf_samples(image, geo, light, MERL_GRID, RadiometricScale(np.ones(3)))
    keep = np.zeros(MERL_GRID.size, dtype=bool)
    keep[everything.bins[::7]] = True
    some = brdf_samples(image, geo, light, MERL_GRID, RadiometricScale(np.ones(3)), keep_bins=keep)
    assert 0 < len(some.bins) < len(everything.bins)
    assert np.all(keep[some.bins])
    assert set(some.bins) == set(everything.bins[keep[everything.bins]])


# -- the fast mapping against the straightforward one ----------------------------------------


def _reference_indices(grid, points, normals, light, eye):
    """Float64 reference: local frames, core.coords.half_diff, core.grid's index maps."""
    wi, wo = local_directions(points, normals, light, eye)
    th, _, td, pd = half_diff(wi, wo)
    return np.stack(grid.index(th, td, pd)), (th, td, np.where(pd < 0, pd + np.pi, pd))


def _assert_same_bins_up_to_rounding(grid, got_bins, want, angles):
    """Equal, or one bin apart on an axis whose reference angle lies on that bin edge.

    float32 puts a value within ~1e-6 rad of an edge on either side; φd is undefined (and
    may differ anywhere) where θh or θd is 0. Returns the fraction that differ.
    """
    got = np.stack(grid.unravel(got_bins))
    assert got_bins.min() >= 0 and got_bins.max() < grid.size
    th, td, pd = angles
    edges = (grid.theta_h_edges(), grid.theta_d_edges(), grid.phi_d_edges())
    sizes = grid.shape
    bad = np.zeros(got_bins.size, dtype=bool)
    for axis, angle in enumerate((th, td, pd)):
        g, w = got[axis], want[axis]
        diff = g != w
        if axis == 2:
            undefined = (th < 1e-4) | (td < 1e-4)
            step = ((g - w) % sizes[2] == 1) | ((w - g) % sizes[2] == 1)
            edge = edges[2][np.maximum(g, w)]
            edge = np.where(
                (g == 0) & (w == sizes[2] - 1) | (w == 0) & (g == sizes[2] - 1), 0, edge
            )
            near = np.minimum(np.abs(angle - edge), np.abs(angle - np.pi - edge)) < 2e-5
            ok = undefined | (step & near)
        else:
            step = np.abs(g - w) == 1
            near = np.abs(angle - edges[axis][np.maximum(g, w)]) < 2e-5
            ok = step & near
        bad |= diff & ~ok
    assert not bad.any(), f"{bad.sum()} pixels in the wrong bin, not at an edge"
    return float(np.mean(got_bins != grid.flat_index(*want)))


def _random_bench(rng, across):
    distance = rng.uniform(150.0, 1500.0)
    diameter = rng.uniform(10.0, 60.0)
    f = across * distance / diameter
    size = across + 8
    axis = rng.normal(size=3) * [1.0, 1.0, 0.2]
    return nominal_bench(
        sphere_diameter_mm=diameter,
        camera_distance_mm=distance,
        light_arm_radius_mm=rng.uniform(150.0, 900.0),
        light_arm_axis=tuple(axis / np.linalg.norm(axis)),
        fx=f,
        fy=f,
        cx=(size - 1) / 2 + rng.uniform(-2, 2),
        cy=(size - 1) / 2 + rng.uniform(-2, 2),
        width=size,
        height=size,
    )


@pytest.mark.parametrize("min_cos", [0.2, 0.0], ids=["default", "clamped-path"])
@pytest.mark.parametrize("grid", [MERL_GRID, Grid(16, 16, 32), Grid(7, 5, 13)], ids=str)
def test_fast_mapping_equals_the_reference_on_random_geometry(rng, grid, min_cos):
    opts = BinningOptions(min_cos=min_cos, light_radius_mm=0.0)
    mismatch = []
    for _ in range(4):
        bench = _random_bench(rng, int(rng.integers(60, 200)))
        geo = SphereGeometry(bench, options=opts)
        hits = sphere_pixels(bench.camera, bench.sphere)
        keep = np.sum((bench.camera.centre - hits.points) * hits.normals, axis=1) > 0
        assert len(geo) <= keep.sum()
        by_flat = {tuple(p): i for i, p in enumerate(hits.pixels)}
        for angle in rng.uniform(-175.0, 175.0, 3):
            light = bench.arm.light_position(angle)
            got = map_pixels(geo, light, grid, chunk=int(rng.integers(500, 5000)))
            if got.bins.size == 0:
                continue
            rows = np.array([by_flat[tuple(p)] for p in geo.pixels[got.pixel]])
            pts, nrm = hits.points[rows], hits.normals[rows]
            want, angles = _reference_indices(grid, pts, nrm, light, bench.camera.centre)
            mismatch.append(_assert_same_bins_up_to_rounding(grid, got.bins, want, angles))
            wi, _ = local_directions(pts, nrm, light, bench.camera.centre)
            assert np.all(wi[:, 2] > min_cos - 1e-6)
    assert len(mismatch) >= 6 and max(mismatch) < 2e-3


class _Pixels(SphereGeometry):
    """A geometry of given sphere normals and view directions (no camera behind them)."""

    def __init__(self, bench, normals, wo):
        self.bench = bench
        self.options = BinningOptions(min_cos=0.0, light_radius_mm=0.0)
        self.pixels = np.zeros((len(normals), 2), dtype=np.int64)
        self.flat = np.arange(len(normals), dtype=np.int64)
        self._p = np.ascontiguousarray((bench.sphere.radius * normals).T, dtype=np.float32)
        self._eye = np.array([0.0, 0.0, -1e6])
        self._set_directions(normals, wo)


def _random_rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    ).transpose(2, 0, 1)


@pytest.mark.parametrize("grid", [MERL_GRID, Grid(16, 16, 32)], ids=str)
def test_fast_mapping_at_bin_edges_and_the_phi_d_fold(rng, full_bench, grid):
    """Pixels placed exactly on bin edges, at φd = 0, ±π/2, π and just either side of the fold."""
    n = 400
    th_e, td_e, pd_e = grid.theta_h_edges(), grid.theta_d_edges(), grid.phi_d_edges()
    th = th_e[rng.integers(0, grid.n_th // 2, n)]
    td = td_e[rng.integers(0, grid.n_td // 2, n)]
    pd = rng.choice(
        np.r_[pd_e, -pd_e[1:-1], 0.0, -0.0, np.pi, 1e-7, -1e-7, np.pi - 1e-7, np.pi / 2],
        n,
    )
    # Off-edge on a random subset of the axes, so every combination is met.
    th = np.where(rng.random(n) < 0.3, th + rng.uniform(0, 0.05, n), th)
    td = np.where(rng.random(n) < 0.3, td + rng.uniform(0, 0.05, n), td)
    wi_l, wo_l = from_half_diff(th, td, pd, rng.uniform(-np.pi, np.pi, n))
    ok = (wi_l[:, 2] > 0.01) & (wo_l[:, 2] > 0.01)
    rot = _random_rotations(rng, n)
    normals = rot[:, :, 2]
    wi = np.einsum("nij,nj->ni", rot, wi_l)
    wo = np.einsum("nij,nj->ni", rot, wo_l)
    sphere = full_bench.sphere
    points = sphere.centre + sphere.radius * normals
    checked = 0
    for i in np.flatnonzero(ok):
        geo = _Pixels(full_bench, normals[i : i + 1], wo[i : i + 1])
        light = points[i] + rng.uniform(200.0, 1000.0) * wi[i]
        got = map_pixels(geo, light, grid)
        assert got.bins.size == 1
        eye = points[i] + 700.0 * wo[i]
        want, angles = _reference_indices(grid, points[i : i + 1], normals[i : i + 1], light, eye)
        _assert_same_bins_up_to_rounding(grid, got.bins, want, angles)
        checked += 1
    assert checked > n // 2


def test_accumulator_sums_runs_of_equal_bins_exactly(rng):
    """Long runs of one bin (neighbouring pixels) and odd sizes, against plain np.add.at."""
    grid = Grid(8, 8, 16)
    bins = np.repeat(rng.integers(0, grid.size, 700), rng.integers(1, 12, 700))[:4001]
    vals = rng.lognormal(size=(bins.size, 3)).astype(np.float32)
    vals[rng.random(bins.size) < 0.01, rng.integers(0, 3)] = np.nan
    acc = Accumulator(grid)
    acc.add(Samples(bins[:1501], vals[:1501]))
    acc.add(Samples(bins[1501:], vals[1501:]))
    acc.add(Samples(bins[:0], vals[:0]))
    count = np.zeros((3, grid.size), dtype=np.int64)
    total = np.zeros((3, grid.size))
    total_sq = np.zeros((3, grid.size))
    for c in range(3):
        ok = np.isfinite(vals[:, c])
        v = vals[ok, c].astype(np.float64)
        np.add.at(count[c], bins[ok], 1)
        np.add.at(total[c], bins[ok], v)
        np.add.at(total_sq[c], bins[ok], v * v)
    assert acc.count.dtype == np.int32
    np.testing.assert_array_equal(acc.count, count)
    np.testing.assert_allclose(acc.total, total, rtol=1e-12)
    np.testing.assert_allclose(acc.total_sq, total_sq, rtol=1e-12)


# -- the compiled kernel (numba) against the numpy path ---------------------------------------


def _blas_sums_like_the_kernel() -> bool:
    """numpy's float32 matmul sums 3 products as an FMA chain (OpenBLAS on x86-64)?

    Then the kernel's bins and values equal the numpy path's bit for bit; with a BLAS that
    sums otherwise the dot products differ by an ulp and a pixel may change bin within
    float32 rounding of an edge.
    """
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 3)).astype(np.float32)
    b = rng.normal(size=(3, 4096)).astype(np.float32)
    f64 = np.float64
    t = (a[:, :1] * b[:1]).astype(f64)
    t = (f64(1) * a[:, 1:2] * b[1:2] + t.astype(np.float32)).astype(np.float32)
    t = (a[:, 2:3].astype(f64) * b[2:3] + t).astype(np.float32)
    return bool(np.array_equal(a @ b, t))


def _both_paths(monkeypatch, fn):
    monkeypatch.setenv("BRDFLAB_NUMBA", "0")
    want = fn()
    monkeypatch.setenv("BRDFLAB_NUMBA", "1")
    return want, fn()


def _random_image(rng, bench):
    cam = bench.camera
    image = rng.lognormal(size=(cam.height, cam.width, 3)).astype(np.float32)
    sat = rng.random((cam.height, cam.width, 3)) < 0.02
    image[sat] = np.where(rng.random(sat.sum()) < 0.5, np.nan, np.inf)  # saturated
    return image


@pytest.mark.parametrize("min_cos", [0.2, 0.0], ids=["default", "clamped-path"])
@pytest.mark.parametrize("grid", [MERL_GRID, Grid(7, 5, 13)], ids=str)
def test_kernel_samples_equal_the_numpy_path(rng, monkeypatch, grid, min_cos):
    from core.acquisition import binning

    monkeypatch.setenv("BRDFLAB_NUMBA", "1")
    assert binning._kernel() is not None  # numba is a dependency: CI runs both paths
    exact = _blas_sums_like_the_kernel()
    checked = 0
    for _ in range(3):
        bench = _random_bench(rng, int(rng.integers(60, 200)))
        opts = BinningOptions(min_cos=min_cos, light_radius_mm=rng.choice([0.0, 30.0]))
        geo = SphereGeometry(bench, options=opts)
        image = _random_image(rng, bench)
        cal = RadiometricScale(rng.uniform(0.5, 2.0, 3))
        keep = rng.random(grid.size) < 0.5
        for angle in rng.uniform(-175.0, 175.0, 3):
            light = bench.arm.light_position(angle)
            for kb in (None, keep):
                run = partial(brdf_samples, image, geo, light, grid, cal, keep_bins=kb)
                want, got = _both_paths(monkeypatch, run)
                checked += want.bins.size
                assert got.bins.dtype == np.int64 and got.values.dtype == np.float32
                if exact or want.bins.size != got.bins.size:
                    np.testing.assert_array_equal(got.bins, want.bins)
                    np.testing.assert_array_equal(got.values, want.values)
                else:  # another BLAS: an ulp in the dot products, a pixel off at an edge
                    same = got.bins == want.bins
                    assert same.mean() > 0.999
                    np.testing.assert_allclose(got.values[same], want.values[same], rtol=1e-4)
    assert checked > 10_000


def test_kernel_accumulator_equals_the_numpy_path(rng, monkeypatch):
    """Same counts; sums equal to float64 rounding (the numpy path adds pairs first)."""
    grid = Grid(8, 8, 16)
    bins = np.repeat(rng.integers(0, grid.size, 700), rng.integers(1, 12, 700))[:4001]
    vals = rng.lognormal(size=(bins.size, 3)).astype(np.float32)
    late = vals[2500:]  # no NaN in the first add: the NaN counts appear mid-way
    late[rng.random(late.shape[0]) < 0.01, rng.integers(0, 3)] = np.nan

    def fill():
        acc = Accumulator(grid)
        acc.add(Samples(bins[:1501], vals[:1501]))
        acc.add(Samples(bins[1501:], vals[1501:]))
        return acc

    want, got = _both_paths(monkeypatch, fill)
    assert np.isnan(vals).any() and got._nan is not None
    np.testing.assert_array_equal(got.count, want.count)
    np.testing.assert_allclose(got.total, want.total, rtol=1e-12)
    np.testing.assert_allclose(got.total_sq, want.total_sq, rtol=1e-12)
    np.testing.assert_allclose(got.mean(), want.mean(), rtol=1e-12)


@pytest.mark.parametrize("numba", ["1", "0"])
def test_add_image_equals_adding_the_samples(rng, monkeypatch, bench, numba):
    """The fused chain (no sample arrays) gives the accumulators add(brdf_samples(...)) gives."""
    monkeypatch.setenv("BRDFLAB_NUMBA", numba)
    geo = SphereGeometry(bench)
    image = _random_image(rng, bench)
    image[..., 1] = np.minimum(image[..., 1], 5.0)  # channel 1: no saturated pixel
    cal = RadiometricScale(np.array([1.0, 1.3, 0.8]))
    keep = rng.random(MERL_GRID.size) < 0.7
    fused, split = Accumulator(MERL_GRID), Accumulator(MERL_GRID)
    for angle in (25.0, 60.0, -110.0):
        light = bench.arm.light_position(angle)
        fused.add_image(image, geo, light, cal, keep_bins=keep)
        split.add(brdf_samples(image, geo, light, MERL_GRID, cal, keep_bins=keep))
    assert split.count.sum() > 10_000
    np.testing.assert_array_equal(fused.count, split.count)
    assert np.any(fused.count[1] > fused.count[0])  # the NaN counts are per channel
    np.testing.assert_array_equal(fused.total, split.total)
    np.testing.assert_array_equal(fused.total_sq, split.total_sq)


def test_numba_switch_and_lazy_import(monkeypatch):
    import subprocess
    import sys

    from core.acquisition import binning

    monkeypatch.setenv("BRDFLAB_NUMBA", "0")
    assert binning._kernel() is None
    monkeypatch.setenv("BRDFLAB_NUMBA", "1")
    assert binning._kernel() is not None
    # Importing the module does not import numba (CLI start-up does not pay for it).
    code = "import sys, core.acquisition.binning; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
