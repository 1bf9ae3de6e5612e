"""What pixels see near the specular peak: the simulated camera integrates a photosite's area,
and the peak view (core.acquisition.pixel_view) models it for the fit and the ideal."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from core import merl
from core.acquisition.bench import Bench, sphere_pixels
from core.acquisition.binning import BinningOptions, SphereGeometry, brdf_samples
from core.acquisition.hdr import bin_rgb, binned_camera
from core.acquisition.pixel_view import bin_positions, peak_bins, peak_view
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.sphere_render import pixel_means, render_sphere, subpixel_offsets
from core.brdf import TabulatedBrdf
from core.grid import Grid
from core.materials.models.lambert import Lambert
from core.materials.models.registry import parse_spec
from core.reconstruction import footprint_fit
from core.tabulate import field_at, tabulate
from devices.cameras.sensor import cfa_colours, mosaic
from devices.cameras.sim_camera import SimCamera
from devices.config import load_rig

GRID = Grid()  # the footprint is a matter of MERL's fine θh bins
ANGLE = 40.0
MAX_TH_DEG = 4.0  # sim-small's binned pixel spans ~1.1° of θh near the mirror point


@pytest.fixture(scope="module")
def bench() -> Bench:
    return load_rig("sim-small").geometry.bench()


@pytest.fixture(scope="module")
def sharp(tmp_path_factory) -> tuple[TabulatedBrdf, str]:
    """A sharp GGX tabulated on the MERL grid, and its file (what the sim camera renders)."""
    table = tabulate(parse_spec("ggx(roughness=0.04,fresnel=gold)").eval, GRID, name="sharp")
    path = tmp_path_factory.mktemp("sharp") / "sharp.binary"
    merl.save(table, path)
    return table, str(path)


def measured_bins(bench: Bench, image: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """The scan's binning of a noise-free radiance mosaic: (bins, (3, n) mean values)."""
    colours = cfa_colours("RGGB", bench.camera.height, bench.camera.width)
    rgb = bin_rgb(image, colours)
    geometry = SphereGeometry(Bench(binned_camera(bench.camera), bench.sphere, bench.arm))
    s = brdf_samples(
        rgb, geometry, bench.arm.light_position(ANGLE), grid, RadiometricScale(np.ones(3))
    )
    bins, inverse = np.unique(s.bins, return_inverse=True)
    sums = np.zeros((3, bins.size))
    for c in range(3):
        np.add.at(sums[c], inverse, s.values[:, c])
    return bins, sums / np.bincount(inverse)


def test_pixel_means_leave_smooth_shading_alone(bench):
    offsets = subpixel_offsets(4)
    assert offsets.shape == (16, 2)
    assert np.allclose(offsets.mean(axis=0), 0) and np.all(np.abs(offsets) < 0.5)
    hits = sphere_pixels(bench.camera, bench.sphere)
    light = bench.arm.light_position(ANGLE)
    lambert = Lambert(albedo=0.8).eval
    centre = render_sphere(bench.camera, bench.sphere, light, lambert, hits=hits)
    inner = np.flatnonzero((centre.wo[:, 2] > 0.3) & (centre.wi[:, 2] > 0.3))
    mean = pixel_means(bench.camera, bench.sphere, light, lambert, hits.pixels[inner], samples=5)
    # Lambertian shading is smooth on the scale of a pixel: the mean is the centre's value.
    assert np.allclose(mean, centre.radiance[inner], rtol=2e-3)


def test_the_sim_camera_integrates_the_peak_and_the_peak_view_models_it(bench, sharp):
    table, path = sharp
    cameras = {
        s: SimCamera(bench, material=path, pixel_samples=s, integrate_theta_h_deg=MAX_TH_DEG + 2)
        for s in (1, 5)
    }
    images = {}
    for s, cam in cameras.items():
        cam.link(arm_angle=lambda: ANGLE)
        cam.connect()
        images[s] = cam.radiance_mosaic(ANGLE)
    # Far from the peak nothing changes; near it the photosites differ.
    changed = images[5] != images[1]
    assert 0 < changed.sum() < 0.05 * np.count_nonzero(images[1])
    view = peak_view(bench, GRID, [ANGLE], cfa="RGGB", samples=3, max_theta_h_deg=MAX_TH_DEG)
    assert view.theta_h_bins == peak_bins(GRID, MAX_TH_DEG) == 19
    assert view.bins.size > 20
    assert np.all(view.bins // (GRID.n_td * GRID.n_pd) < view.theta_h_bins)
    for c in range(3):  # each pixel's row sums to about 1 (its rays hit the sphere, lit)
        sums = np.asarray(view.rows[c].sum(axis=1)).ravel()
        assert np.all((sums > 0.5) & (sums < 1.2))
    bins, values = measured_bins(bench, images[5], GRID)
    keep = np.isin(bins, view.bins)
    at = np.searchsorted(view.bins, bins[keep])
    flat = table.values.reshape(3, -1)
    positions = bin_positions(bench, GRID, [ANGLE])
    point = field_at(table.values, positions).reshape(3, -1)
    for c in range(3):
        model = view.apply(flat[c], c)[at]
        err = values[c, keep] / model - 1
        naive = values[c, keep] / point[c, bins[keep]] - 1
        # The model of pixel areas, with 3×3 rays a photosite against the camera's 5×5,
        # predicts every bin near the peak; each pixel's mean position is off.
        assert np.sqrt(np.mean(err**2)) < 0.03, c
        assert np.max(np.abs(err)) < 0.1, c
        assert np.sqrt(np.mean(naive**2)) > 3 * np.sqrt(np.mean(err**2)), c


def test_a_light_of_finite_size_is_integrated_by_the_camera_and_modelled_by_the_view(bench, sharp):
    """A light 40 mm across at 600 mm spreads the half vector by ~1°, a binned pixel's span
    on sim-small: the peak a pixel sees is blurred by the light as much as by its own area."""
    table, path = sharp
    wide = Bench(bench.camera, bench.sphere, dataclasses.replace(bench.arm, diameter=40.0))
    images = {}
    for name, b in (("point", bench), ("disk", wide)):
        cam = SimCamera(b, material=path, pixel_samples=5, integrate_theta_h_deg=MAX_TH_DEG + 2)
        cam.link(arm_angle=lambda: ANGLE)
        cam.connect()
        images[name] = cam.radiance_mosaic(ANGLE)
    views = {
        name: peak_view(b, GRID, [ANGLE], cfa="RGGB", samples=3, max_theta_h_deg=MAX_TH_DEG)
        for name, b in (("point", bench), ("disk", wide))
    }
    flat = table.values.reshape(3, -1)
    bins, values = measured_bins(bench, images["disk"], GRID)  # binned by the light's centre
    for c in range(3):
        errs = {}
        for name, view in views.items():
            keep = np.isin(bins, view.bins)
            at = np.searchsorted(view.bins, bins[keep])
            errs[name] = values[c, keep] / view.apply(flat[c], c)[at] - 1
        assert np.sqrt(np.mean(errs["disk"] ** 2)) < 0.03, c
        assert np.sqrt(np.mean(errs["point"] ** 2)) > 3 * np.sqrt(np.mean(errs["disk"] ** 2)), c
    # the light's extent lowers the brightest pixel: the peak is spread over more of them
    assert images["disk"].max() < 0.9 * images["point"].max()


def test_the_light_points_cover_its_disk_evenly_facing_the_sphere(bench):
    arm = dataclasses.replace(bench.arm, diameter=30.0)
    centre = arm.light_position(ANGLE)
    pts = arm.light_points(ANGLE, 64)
    towards = (arm.pivot - centre) / np.linalg.norm(arm.pivot - centre)
    r = np.linalg.norm(pts - centre, axis=1)
    assert pts.shape == (64, 3) and np.all(r <= 15.0 + 1e-9)
    assert np.allclose((pts - centre) @ towards, 0, atol=1e-9)  # in the disk's plane
    assert np.allclose(pts.mean(axis=0), centre, atol=0.5)
    # equal areas: the fraction within radius ρ is (ρ / 15)²
    assert abs(np.mean(r < 7.5) - 0.25) < 0.03
    assert np.array_equal(bench.arm.light_points(ANGLE), bench.arm.light_position(ANGLE)[None])
    with pytest.raises(ValueError, match="light diameter"):
        dataclasses.replace(bench.arm, diameter=-1.0)


def test_the_peak_view_is_what_the_fit_and_the_ideal_take(bench, sharp):
    table, _ = sharp
    view = peak_view(bench, GRID, [ANGLE], cfa="RGGB", samples=2, max_theta_h_deg=MAX_TH_DEG)
    flat = table.values.reshape(3, -1)
    seen = np.stack([view.apply(flat[c], c) for c in range(3)])
    # With a single table of weight 1, apply is a plain weighted mean: a constant stays itself.
    one = np.ones(GRID.size)
    assert np.allclose(view.apply(one, 0), np.asarray(view.rows[0].sum(axis=1)).ravel())
    # A NaN corner is left out and the rest renormalised, not propagated.
    holes = flat[1].copy()
    holes[view.rows[1][0].indices[0]] = np.nan
    assert np.all(np.isfinite(view.apply(holes, 1)))
    # The fit's rows at those bins are the view's (a one-table corpus).

    class One:
        values = table.values[None]

    layout = footprint_fit.Layout(GRID, math.radians(0.5))
    base = footprint_fit.channel_tables(One, 1, layout.valid)
    rows = footprint_fit.with_peak_view(One, 1, base, layout, view)
    cols, inside = layout.columns(view.bins)
    assert np.allclose(rows[0, cols], seen[1, inside], rtol=1e-5)
    share = footprint_fit.peak_share(view, 1, layout)
    assert share.max() > 0.2 and np.all(share >= 0) and np.count_nonzero(share) < 50


def test_each_channel_lies_where_its_photosites_do(bench):
    angles = [30.0, 120.0]
    plain = bin_positions(bench, GRID, angles)
    coloured = bin_positions(bench, GRID, angles, cfa="RGGB")
    assert plain.shape == (3, *GRID.shape) and coloured.shape == (3, 3, *GRID.shape)
    seen = np.isfinite(plain[0])
    assert np.array_equal(np.isfinite(coloured[1, 0]), seen)
    finite = np.isfinite(coloured)
    assert np.all((coloured[finite] >= 0) & (coloured[finite] <= 1))
    # Green is the block's two diagonal photosites: about the binned centre. Red and blue sit a
    # quarter of a binned pixel off it in opposite directions: along θd, opposite offsets.
    d_red = coloured[0, 1][seen] - plain[1][seen]
    d_green = coloured[1, 1][seen] - plain[1][seen]
    d_blue = coloured[2, 1][seen] - plain[1][seen]
    assert np.sqrt(np.mean(d_green**2)) < 0.5 * np.sqrt(np.mean(d_red**2))
    assert np.corrcoef(d_red, d_blue)[0, 1] < -0.5
    with pytest.raises(ValueError, match="Bayer"):
        bin_positions(bench, GRID, angles, cfa="RGBW")


def test_the_sim_cameras_pixel_integration_is_a_checked_rig_key():
    from core.errors import ConfigError

    config = load_rig("sim-small")
    for bad in (0, 65):
        with pytest.raises(ConfigError, match="pixel_samples"):
            config.with_settings("camera", pixel_samples=bad).build("camera")
    cam = config.with_settings("camera", pixel_samples=2, integrate_theta_h_deg=1.0).build("camera")
    assert cam.pixel_samples == 2 and cam.integrate_theta_h == pytest.approx(math.radians(1.0))


def test_each_colour_is_divided_by_its_own_photosites_irradiance(bench):
    """A Lambertian sample under grazing light: the binned pixel's red and blue photosites see
    another irradiance than its centre; with the Bayer pattern known the binning divides each
    colour by its own, and every colour reads albedo/π."""
    albedo = np.array([0.6, 0.5, 0.4])
    angle = 120.0  # light at 60° from the view's far side: grazing over much of the lit part
    hits = sphere_pixels(bench.camera, bench.sphere)
    light = bench.arm.light_position(angle)
    out = render_sphere(bench.camera, bench.sphere, light, Lambert(albedo=albedo).eval, hits=hits)
    colours = cfa_colours("RGGB", bench.camera.height, bench.camera.width)
    image = bin_rgb(mosaic(out.pixels, out.radiance, colours), colours)
    errors = {}
    for cfa in (None, "RGGB"):
        options = BinningOptions(cfa=cfa)
        geometry = SphereGeometry(
            Bench(binned_camera(bench.camera), bench.sphere, bench.arm), options=options
        )
        gains = geometry.colour_gains(light)
        if cfa is None:
            assert gains is None
        else:
            assert gains.shape == (len(geometry), 3) and np.all(np.isfinite(gains))
        s = brdf_samples(image, geometry, light, GRID, RadiometricScale(np.ones(3)))
        grazing = GRID.unravel(s.bins)[1] >= 60  # θd ≥ 60°: the light well off the view
        rel = s.values[grazing] / (albedo / np.pi) - 1
        errors[cfa] = np.sqrt(np.mean(rel**2, axis=0))
    # Green sits about the centre either way; red and blue are off until divided by their own.
    assert errors[None][1] < 0.004 and errors["RGGB"][1] < 0.004
    for c in (0, 2):
        assert errors[None][c] > 0.01, errors
        assert errors["RGGB"][c] < 0.25 * errors[None][c], errors
    with pytest.raises(ValueError, match="Bayer"):
        BinningOptions(cfa="XYZW")
