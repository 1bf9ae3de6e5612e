"""Preview images: lit sphere, θh × θd slice, incidence-plane polar plot, tone map and PNG."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.brdf import TabulatedBrdf
from core.errors import BrdflabError, ConfigError
from core.grid import MERL_GRID
from core.output import preview
from core.tabulate import tabulate

ALBEDO = np.array([0.8, 0.5, 0.2])
SIZE = 48


@pytest.fixture
def lambert(small_grid) -> TabulatedBrdf:
    """A table of the Lambertian BRDF ρ/π (NaN on invalid bins, as tabulated)."""
    return tabulate(lambda wi, wo: np.tile(ALBEDO / np.pi, (len(wi), 1)), small_grid)


@pytest.fixture
def flat(small_grid) -> TabulatedBrdf:
    """ρ/π in every bin, invalid ones too, so even grazing lookups have a value."""
    return TabulatedBrdf(
        np.broadcast_to((ALBEDO / np.pi)[:, None, None, None], (3, *small_grid.shape))
    )


def test_lambert_sphere_lit_from_the_camera_is_rho_over_pi_cos(lambert):
    img = preview.sphere(lambert, size=SIZE, light=(0.0, 0.0), intensity=2.0)
    assert img.shape == (SIZE, SIZE, 3)
    assert img.dtype == np.float32
    normals, inside = preview.sphere_normals(SIZE)
    want = ALBEDO / np.pi * 2.0 * normals[..., 2:3]
    centre = SIZE // 2
    np.testing.assert_allclose(img[centre, centre], want[centre, centre], rtol=1e-6)
    row, col = SIZE // 2, SIZE // 8  # far left of the centre line, a grazing normal
    assert normals[row, col, 2] < 0.75
    np.testing.assert_allclose(img[row, col], want[row, col], rtol=1e-6)
    np.testing.assert_allclose(img[inside], want[inside], rtol=1e-5)
    assert not img[~inside].any()
    assert not inside[0, 0]
    assert inside[centre, centre]


def test_light_from_the_side_lights_half_the_sphere(flat, lambert):
    img = preview.sphere(flat, size=SIZE, light=(np.pi / 2, 0.0))  # from the image's right
    normals, inside = preview.sphere_normals(SIZE)
    right = inside & (normals[..., 0] > 0)
    left = inside & (normals[..., 0] < 0)
    np.testing.assert_allclose(img[right], ALBEDO / np.pi * normals[right][:, :1], rtol=1e-5)
    assert not img[left].any()
    # A direction vector gives the same picture as its angles.
    np.testing.assert_array_equal(preview.sphere(flat, size=SIZE, light=(1.0, 0.0, 0.0)), img)
    # A table unmeasured below the horizon leaves only a thin dark seam at the terminator.
    tabulated = preview.sphere(lambert, size=SIZE, light=(np.pi / 2, 0.0))
    assert np.all(tabulated[inside & (normals[..., 0] > 0.15)] > 0)
    assert not tabulated[left].any()


def test_sphere_options_alpha_nearest_and_analytic_materials(flat):
    rgba = preview.sphere(flat, size=SIZE, alpha=True)
    _, inside = preview.sphere_normals(SIZE)
    assert rgba.shape == (SIZE, SIZE, 4)
    np.testing.assert_array_equal(rgba[..., 3], inside)
    nearest = preview.sphere(flat, size=SIZE, interpolation="nearest")
    np.testing.assert_allclose(nearest, rgba[..., :3], rtol=1e-6)

    class Analytic:  # anything with eval(wi, wo) renders, e.g. a core.materials.models Material
        def eval(self, wi, wo):
            return np.tile(ALBEDO / np.pi, (len(wi), 1))

    np.testing.assert_allclose(preview.sphere(Analytic(), size=SIZE), nearest, rtol=1e-6)
    unmeasured = flat.with_values(np.full(flat.values.shape, np.nan))
    assert not preview.sphere(unmeasured, size=SIZE).any()  # renders black, never NaN
    with pytest.raises(ConfigError):
        preview.sphere(flat, size=SIZE, interpolation="cubic")
    with pytest.raises(ConfigError):
        preview.sphere(flat, size=SIZE, light=(0.0, 0.0, 0.0))


def test_glossy_highlight_sits_at_the_half_vector_normal(small_grid):
    def phong(wi, wo):
        h = wi + wo
        cos_h = h[:, 2] / np.linalg.norm(h, axis=1)
        return np.tile(np.clip(cos_h, 0, 1)[:, None] ** 50, (1, 3))

    light = (np.radians(40), 0.0)
    img = preview.sphere(tabulate(phong, small_grid), size=64, light=light)
    normals, _ = preview.sphere_normals(64)
    peak = np.unravel_index(np.argmax(img[..., 0]), img.shape[:2])
    # The mirror normal bisects view and light: 20° towards +x.
    assert np.degrees(np.arccos(normals[peak][2])) == pytest.approx(20, abs=4)
    assert normals[peak][0] > 0


def test_slice_is_the_table_at_the_phi_d_bin(small_grid, rng):
    values = rng.uniform(0, 1, (3, *small_grid.shape))
    b = TabulatedBrdf(values)
    img = preview.slice_image(b, phi_d=np.pi / 2)
    assert img.shape == (small_grid.n_th, small_grid.n_td, 3)
    k = int(small_grid.phi_d_index(np.pi / 2))
    np.testing.assert_array_equal(img, np.moveaxis(values[:, :, :, k], 0, -1).astype(np.float32))
    np.testing.assert_array_equal(
        preview.slice_image(values, phi_d=0.05)[..., 2], values[2, :, :, 0].astype(np.float32)
    )


def test_polar_curve_of_lambert_is_constant(flat):
    plot = preview.polar(flat, theta_i=np.radians(30), samples=90, size=200)
    assert plot.theta_o.shape == (90,)
    assert np.all(np.abs(plot.theta_o) < np.pi / 2)
    np.testing.assert_allclose(plot.values, np.tile(ALBEDO / np.pi, (90, 1)), rtol=1e-9)
    assert plot.image.dtype == np.uint8
    assert plot.image.shape == (120, 200, 3)
    # Each channel's curve is drawn in its own colour on the white background.
    red = (plot.image[..., 0] > 150) & (plot.image[..., 1] < 100) & (plot.image[..., 2] < 100)
    assert red.sum() > 50


def test_polar_puts_the_mirror_direction_at_positive_theta_o(small_grid):
    def spike(wi, wo):
        h = wi + wo
        return np.tile((h[:, 2] / np.linalg.norm(h, axis=1))[:, None] ** 200, (1, 3))

    for scale in preview.SCALES:
        plot = preview.polar(tabulate(spike, small_grid), theta_i=np.radians(50), scale=scale)
        assert np.degrees(plot.theta_o[np.nanargmax(plot.values[:, 0])]) == pytest.approx(50, abs=3)
    with pytest.raises(ConfigError):
        preview.polar(tabulate(spike, small_grid), theta_i=np.radians(95))


def test_srgb_endpoints_and_auto_exposure():
    img = np.zeros((2, 2, 3), dtype=np.float32)
    img[0, 0] = 1.0
    img[1, 1] = [np.nan, 0.5, -1.0]
    out = preview.to_srgb8(img, exposure=1.0, auto=False)
    assert out.dtype == np.uint8
    assert out[0, 0].tolist() == [255, 255, 255]
    assert out[0, 1].tolist() == [0, 0, 0]
    assert out[1, 1].tolist() == [0, 188, 0]  # sRGB(0.5) = 0.7354
    # Auto exposure maps the brightest lit pixels to white whatever the absolute scale.
    assert preview.to_srgb8(img * 1e-3, percentile=100)[0, 0].tolist() == [255, 255, 255]
    assert preview.auto_exposure(np.zeros((3, 3, 3))) == 1.0
    rgba = preview.to_srgb8(np.ones((2, 2, 4)), auto=False)
    assert rgba[..., 3].tolist() == [[255, 255], [255, 255]]


def test_png_round_trip_in_rgb_order(tmp_path):
    img8 = np.zeros((5, 7, 3), dtype=np.uint8)
    img8[..., 0] = 200  # red
    path = preview.write_png(tmp_path / "red.png", img8)
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert back.shape == (5, 7, 3)
    assert back[0, 0].tolist() == [0, 0, 200]  # OpenCV reads BGR
    assert [p.name for p in tmp_path.iterdir()] == ["red.png"]  # no temporary left behind
    rgba = np.full((4, 4, 4), 9, dtype=np.uint8)
    assert cv2.imread(str(preview.write_png(tmp_path / "a.png", rgba)), -1).shape == (4, 4, 4)


def test_png_into_a_missing_folder_is_a_user_error(tmp_path):
    with pytest.raises(BrdflabError, match="does not exist"):
        preview.write_png(tmp_path / "nope" / "x.png", np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(BrdflabError):
        preview.write_png(tmp_path / "x.png", np.zeros((2, 2, 3)))  # float: tone-map first


@pytest.mark.slow
def test_full_resolution_glossy_sphere(tmp_path):
    def blinn(wi, wo):
        h = wi + wo
        cos_h = np.clip(h[:, 2] / np.linalg.norm(h, axis=1), 0, 1)
        return ALBEDO / np.pi + 0.5 * cos_h[:, None] ** 300

    table = tabulate(blinn, MERL_GRID)
    img = preview.sphere(table, size=128)
    assert np.isfinite(img).all()
    assert img.max() > 10 * img[img > 0].min()
    out = preview.write_png(tmp_path / "s.png", preview.to_srgb8(img))
    assert cv2.imread(str(out)).shape == (128, 128, 3)


def test_log_compress_is_monotonic_and_keeps_missing():
    from core.output.preview import log_compress

    img = np.array([[0.01, 0.1, 1.0, 1000.0, np.nan]])
    out = log_compress(img, percentile=0.0)
    assert np.all(np.diff(out[0, :4]) > 0)
    assert out[0, 0] == pytest.approx(np.log(2.0))  # the reference value maps to log 2
    assert np.isnan(out[0, 4])
