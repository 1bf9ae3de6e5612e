"""The half/diff grid: index maps, edges, positions, validity."""

from __future__ import annotations

import numpy as np
import pytest

from core.coords import cosines, from_half_diff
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


def test_reachable_bins_merl_counts():
    g = MERL_GRID
    reach = g.reachable
    th, td, pd = g.mesh()
    ci, co = cosines(th, td, pd)
    at_edge = (ci > 0) & (co > 0)
    # docs/reference-facts.md: 1,096,216 bins valid at centres, 1,111,432 at lower edges; a renderer
    # reaches both and 2,612 more (φd bins below 90° whose upper edge is valid).
    assert (g.valid.sum(), at_edge.sum(), reach.sum()) == (1_096_216, 1_111_432, 1_114_044)
    assert not (g.valid & ~reach).any() and not (at_edge & ~reach).any()
    with pytest.raises(ValueError):
        reach[0, 0, 0] = False


@pytest.mark.parametrize("grid", [MERL_GRID, Grid(16, 16, 32), Grid(5, 7, 11)])
def test_tabulation_points_lower_edge_or_a_valid_point_of_the_bin(grid):
    th, td, pd = grid.tabulation_points()
    lo = grid.mesh()
    moved = (th != lo[0]) | (td != lo[1]) | (pd != lo[2])
    reach = grid.reachable
    # Lower edges wherever both directions are above the horizon there.
    wi, wo = from_half_diff(*lo)
    at_edge = ((wi[:, 2] > 0) & (wo[:, 2] > 0)).reshape(grid.shape)
    assert np.array_equal(moved, reach & ~at_edge)
    # Elsewhere in a reachable bin: a point of that bin, valid as a material's eval judges it.
    wi, wo = from_half_diff(th[moved], td[moved], pd[moved])
    assert ((wi[:, 2] > 0) & (wo[:, 2] > 0)).all()
    flat = grid.flat_index(*grid.index(th[moved], td[moved], pd[moved]))
    assert np.array_equal(flat, np.flatnonzero(moved.ravel()))
    # Where the centre is valid, the centre.
    c = grid.mesh(where="centres")
    both = moved & grid.valid
    assert all(np.array_equal(a[both], b[both]) for a, b in zip((th, td, pd), c, strict=True))


def test_every_bin_with_a_valid_point_is_reachable(rng):
    g = Grid(16, 16, 32)
    # Dense random points in index space (bin edges included), kept where valid.
    u, v, w = (rng.uniform(0, n, 2_000_000) for n in g.shape)
    u[:1000], v[1000:2000], w[2000:3000] = (np.floor(a[:1000]) for a in (u, v, w))
    th, td, pd = (u / g.n_th) ** 2 * np.pi / 2, v / g.n_td * np.pi / 2, w / g.n_pd * np.pi
    ci, co = cosines(th, td, pd)
    ok = (ci > 0) & (co > 0)
    hit = np.zeros(g.size, dtype=bool)
    hit[g.flat_index(*g.index(th[ok], td[ok], pd[ok]))] = True
    assert not (hit & ~g.reachable.ravel()).any()
    # The other way round (each reachable bin holds a valid point) is its tabulation point;
    # random points miss the thinnest slivers.
    assert hit.sum() > 0.98 * g.reachable.sum()


def test_random_valid_pairs_land_in_reachable_bins(rng):
    n = 1_000_000
    wi, wo = rng.normal(size=(2, n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    flat = MERL_GRID.lookup_index(wi, wo)
    assert MERL_GRID.reachable.ravel()[flat].all()
    # Judged at bin centres alone, 0.67 % of them would land in a bin counted invalid.
    assert 0.004 < np.mean(~MERL_GRID.valid.ravel()[flat]) < 0.01


def test_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="n_td"):
        Grid(90, 0, 180)
