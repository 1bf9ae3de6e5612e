"""The half/diff grid: index maps, edges, positions, validity."""

from __future__ import annotations

import numpy as np
import pytest

from core.coords import cosines
from core.grid import MERL_GRID, Grid

from .reference_reader import phi_diff_index, theta_diff_index, theta_half_index


def test_index_maps_match_reference_reader(rng):
    th = rng.uniform(-0.1, np.pi / 2 + 0.1, 3000)
    td = rng.uniform(-0.1, np.pi / 2 + 0.1, 3000)
    pd = rng.uniform(-np.pi, np.pi, 3000)
    g = MERL_GRID
    assert np.array_equal(g.theta_h_index(th), [theta_half_index(x) for x in th])
    assert np.array_equal(g.theta_d_index(td), [theta_diff_index(x) for x in td])
    assert np.array_equal(g.phi_d_index(pd), [phi_diff_index(x) for x in pd])


@pytest.mark.parametrize("grid", [MERL_GRID, Grid(16, 16, 32), Grid(5, 7, 11)])
def test_positions_and_centres_fall_in_their_own_bins(grid):
    th, td, pd = grid.centres()
    assert np.array_equal(grid.theta_h_index(th), np.arange(grid.n_th))
    assert np.array_equal(grid.theta_d_index(td), np.arange(grid.n_td))
    assert np.array_equal(grid.phi_d_index(pd), np.arange(grid.n_pd))
    # Lower edges sit on bin boundaries; nudged inward they must land in their own bin.
    th, td, pd = grid.positions()
    eps = 1e-9
    assert np.array_equal(grid.theta_h_index(th + eps), np.arange(grid.n_th))
    assert np.array_equal(grid.theta_d_index(td + eps), np.arange(grid.n_td))
    assert np.array_equal(grid.phi_d_index(pd + eps), np.arange(grid.n_pd))


def test_theta_h_edges_are_dense_near_the_peak():
    e = MERL_GRID.theta_h_edges()
    assert e[0] == 0.0 and e[-1] == pytest.approx(np.pi / 2)
    widths = np.diff(e)
    assert np.all(np.diff(widths) > 0)
    assert widths[0] == pytest.approx(np.pi / 2 / 8100)


def test_flat_index_is_merl_layout_and_unravel_inverts_it(rng):
    g = MERL_GRID
    i = rng.integers(0, 90, 100)
    j = rng.integers(0, 90, 100)
    k = rng.integers(0, 180, 100)
    flat = g.flat_index(i, j, k)
    assert np.array_equal(flat, k + 180 * (j + 90 * i))
    assert all(np.array_equal(a, b) for a, b in zip(g.unravel(flat), (i, j, k), strict=True))


def test_valid_mask_counts_and_geometry():
    g = MERL_GRID
    assert g.valid.shape == g.shape
    # ~1.1 million of 1.458 million bins see both directions above the horizon.
    assert 1_090_000 < g.valid.sum() < 1_120_000
    th, td, pd = g.mesh(where="centres")
    ci, co = cosines(th, td, pd)
    assert np.array_equal(g.valid, (ci > 0) & (co > 0))
    # Normal incidence region always valid; grazing θd with θh large never.
    assert g.valid[0, 0, :].all()
    assert not g.valid[-1, -1, 0]
    with pytest.raises(ValueError):
        g.valid[0, 0, 0] = False


def test_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="n_td"):
        Grid(90, 0, 180)
