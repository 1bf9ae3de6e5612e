"""TabulatedBrdf lookups: nearest bin and trilinear."""

from __future__ import annotations

import numpy as np
import pytest

from core import merl
from core.brdf import TabulatedBrdf
from core.coords import from_half_diff
from core.grid import MERL_GRID, Grid
from core.materials.models.registry import make
from core.tabulate import cell_means, corner_weights, field_at, tabulate

from .lookup_sets import assert_reads_the_readers_bins


def test_trilinear_hits_table_values_at_tabulation_positions(small_grid, rng):
    values = rng.uniform(0.1, 1.0, (3, *small_grid.shape))
    b = TabulatedBrdf(values)
    th, td, pd = small_grid.positions()
    i = rng.integers(1, small_grid.n_th - 1, 200)
    j = rng.integers(1, small_grid.n_td - 1, 200)
    k = rng.integers(0, small_grid.n_pd, 200)
    got = b.eval_angles_trilinear(th[i], td[j], pd[k])
    np.testing.assert_allclose(got, values[:, i, j, k].T, rtol=1e-9)


def test_trilinear_is_exact_for_functions_linear_in_index_space(small_grid, rng):
    g = small_grid
    u, v, _w = np.meshgrid(np.arange(g.n_th), np.arange(g.n_td), np.arange(g.n_pd), indexing="ij")
    # φd wraps with period π, so keep the function independent of it.
    f = 0.5 + 0.1 * u + 0.05 * v
    b = TabulatedBrdf(np.stack([f, 2 * f, 3 * f]))
    a = rng.uniform(0.0, g.n_th - 1, 300)
    c = rng.uniform(0.0, g.n_td - 1, 300)
    theta_h = (a / g.n_th) ** 2 * np.pi / 2
    theta_d = c / g.n_td * np.pi / 2
    phi_d = rng.uniform(0, np.pi, 300)
    got = b.eval_angles_trilinear(theta_h, theta_d, phi_d)
    want = 0.5 + 0.1 * a + 0.05 * c
    np.testing.assert_allclose(got[:, 0], want, rtol=1e-9)
    np.testing.assert_allclose(got[:, 2], 3 * want, rtol=1e-9)


def test_trilinear_skips_missing_neighbours(small_grid):
    values = np.full((3, *small_grid.shape), 2.0)
    values[:, 3, 4, :] = np.nan
    b = TabulatedBrdf(values)
    th, td, pd = small_grid.positions()
    # Halfway between a missing θh row and a measured one: only the measured one counts.
    theta_h = (3.5 / small_grid.n_th) ** 2 * np.pi / 2
    got = b.eval_angles_trilinear(np.array([theta_h]), np.array([td[4]]), np.array([pd[5]]))
    np.testing.assert_allclose(got, 2.0)
    all_missing = TabulatedBrdf(np.full((3, *small_grid.shape), np.nan))
    assert np.isnan(all_missing.eval_angles_trilinear(th[:1], td[:1], pd[:1])).all()


def test_nearest_eval_of_tabulated_function_at_positions(small_grid):
    b = tabulate(lambda wi, wo: np.stack([wi[:, 2] * wo[:, 2]] * 3, axis=1), small_grid)
    th, td, pd = small_grid.positions()
    # Directions a hair inside each bin look up that bin's tabulated value.
    i, j, k = np.meshgrid(np.arange(16), np.arange(16), np.arange(32), indexing="ij")
    keep = small_grid.valid[i, j, k] & (i > 0) & (j > 0)
    i, j, k = i[keep], j[keep], k[keep]
    wi, wo = from_half_diff(th[i] + 1e-9, td[j] + 1e-9, pd[k] + 1e-9)
    np.testing.assert_array_equal(b.eval(wi, wo)[:, 0], b.values[0, i, j, k])
    assert np.isnan(b.values[:, ~small_grid.reachable]).all()
    assert np.isfinite(b.values[:, small_grid.reachable]).all()
    assert b.meta["tabulation"] == "lower-edge"


@pytest.fixture(scope="module")
def sharp_ggx():
    """An analytic material with a sharp specular peak, on MERL's grid."""
    return tabulate(make("ggx", roughness=0.05).eval, MERL_GRID, name="ggx-0.05")


def test_eval_reads_the_reference_readers_bin_on_structured_sets(sharp_ggx):
    assert_reads_the_readers_bins(sharp_ggx, seed=5)


def test_synthesised_lambertian_reads_albedo_over_pi_at_every_valid_pair(tmp_path, rng):
    """What `brdflab synth lambert` writes: every bin a valid pair reaches holds albedo/π."""
    albedo = 0.5
    merl.save(tabulate(make("lambert", albedo=albedo).eval, MERL_GRID), tmp_path / "l.binary")
    table = merl.load(tmp_path / "l.binary")
    n = 500_000
    wi, wo = rng.normal(size=(2, n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    got = table.eval(wi, wo)
    assert np.mean(np.isnan(got).any(axis=1)) <= 1e-4
    ok = np.isfinite(got).all(axis=1)
    assert (got[ok] == albedo / np.pi).all()
    # No bin holds 0 (valid at its centre, tabulated at a lower edge below the horizon).
    finite = table.values[np.isfinite(table.values)]
    assert (finite == albedo / np.pi).all()
    assert np.array_equal(table.measured(), MERL_GRID.reachable)


def test_cell_means_are_the_trilinear_field_averaged_over_each_bin():
    grid = Grid(8, 8, 16)
    rng = np.random.default_rng(21)
    values = rng.uniform(0.5, 2.0, (3, *grid.shape))
    values[:, 4, 4, 4] = np.nan  # an unmeasured corner is left out, as the lookup leaves it out
    table = TabulatedBrdf(values)
    means = cell_means(values)
    n = 40_000
    for i, j, k in ((2, 3, 5), (5, 1, 15)):  # (5, 1, 15): φd wraps to bin 0
        u, v, w = (x + rng.random(n) for x in (i, j, k))
        th = (u / grid.n_th) ** 2 * np.pi / 2  # θh in its square-root index space
        mc = table.eval_angles_trilinear(th, v / grid.n_td * np.pi / 2, w / grid.n_pd * np.pi)
        np.testing.assert_allclose(means[:, i, j, k], mc.mean(axis=0), rtol=5e-3)
    # A bin with an unmeasured corner: the mean of the other seven.
    corners = values[:, 3:5, 3:5, 3:5].reshape(3, -1)
    np.testing.assert_allclose(means[:, 3, 3, 3], np.nanmean(corners, axis=1))
    last = cell_means(np.ones((1, 2, 2, 4)) * np.arange(2)[None, :, None, None])
    np.testing.assert_allclose(last[0, 1], 1.0)  # the last θh bin: its own value above it
    np.testing.assert_allclose(last[0, 0], 0.5)
    assert np.all(np.isnan(cell_means(np.full((1, 2, 2, 2), np.nan))))


def test_the_field_at_a_position_within_each_bin():
    rng = np.random.default_rng(5)
    values = rng.uniform(0.5, 2.0, (3, 6, 5, 8))
    values[:, 2, 2, 2] = np.nan
    known = np.isfinite(values)
    at_edge = field_at(values, np.zeros((3, 6, 5, 8)))
    np.testing.assert_array_equal(at_edge[known], values[known])  # 0: the lower edge itself
    np.testing.assert_allclose(field_at(values, None), cell_means(values))
    offsets = rng.random((3, 6, 5, 8))
    offsets[1, 0, 0, 0] = np.nan  # NaN: the bin's centre
    field = field_at(values, offsets)
    grid = Grid(6, 5, 8)
    bins = np.arange(grid.size)
    index, weight = corner_weights(grid.shape, bins, offsets)
    np.testing.assert_allclose(weight.sum(axis=0), 1.0)
    flat = values.reshape(3, -1)[:, index]  # (3, 8, n)
    w = np.where(np.isfinite(flat), weight, 0.0)
    direct = np.nansum(flat * w, axis=1) / w.sum(axis=1)
    np.testing.assert_allclose(direct, field.reshape(3, -1))
    centre = offsets.copy()
    centre[1, 0, 0, 0] = 0.5
    np.testing.assert_allclose(field[:, 0, 0, 0], field_at(values, centre)[:, 0, 0, 0])
