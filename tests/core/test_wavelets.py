"""3-D Haar transform and Common Wavelet Basis analysis."""

from __future__ import annotations

import numpy as np
import pytest
import pywt

from core.grid import MERL_GRID, Grid
from core.reconstruction.cwb import Transform, analyze, cube_side, keep_largest, project, to_domain
from core.reconstruction.wavelets import coefficient_level, haar3, ihaar3


def test_haar_is_orthonormal_and_inverts(rng):
    x = rng.normal(size=(32, 32, 32)).astype(np.float32)
    c = haar3(x)
    assert np.sum(c.astype(np.float64) ** 2) == pytest.approx(
        np.sum(x.astype(np.float64) ** 2), rel=1e-5
    )
    np.testing.assert_allclose(ihaar3(c), x, atol=1e-5)


def test_haar_layout_matches_pywavelets(rng):
    x = rng.normal(size=(16, 16, 16))
    arr, _ = pywt.coeffs_to_array(pywt.wavedecn(x, "haar", mode="periodization"))
    np.testing.assert_allclose(np.abs(haar3(x)), np.abs(arr), atol=1e-5)


def test_constant_cube_has_one_coefficient():
    c = haar3(np.full((8, 8, 8), 2.0))
    assert c[0, 0, 0] == pytest.approx(2.0 * 8**1.5)
    c[0, 0, 0] = 0
    assert np.abs(c).max() < 1e-5


def test_levels_count_seven_times_eight_to_the_level():
    levels = coefficient_level(np.arange(16**3), 16)
    got = dict(zip(*np.unique(levels, return_counts=True), strict=True))
    assert got == {-1: 1, 0: 7, 1: 56, 2: 448, 3: 3584}


def test_keep_largest_meets_precision_with_fewest(rng):
    c = rng.normal(size=4096) * np.exp(-np.arange(4096) / 300)
    kept = keep_largest(c, precision=0.03)
    dropped = np.setdiff1d(np.arange(c.size), kept)
    err = np.sqrt(np.sum(c[dropped] ** 2) / np.sum(c**2))
    assert err <= 0.03
    # One fewer (drop the smallest kept) would break the precision.
    smallest = kept[np.argmin(np.abs(c[kept]))]
    err_more = np.sqrt((np.sum(c[dropped] ** 2) + c[smallest] ** 2) / np.sum(c**2))
    assert err_more > 0.03


def test_cube_side_for_merl_is_256():
    assert cube_side(MERL_GRID) == 256
    assert cube_side(Grid(16, 16, 32)) == 32


def _smooth_materials(grid, n, rng):
    th, _td, _pd = grid.mesh()
    for i in range(n):
        rough = rng.uniform(0.05, 0.3)
        spec = np.exp(-((th / rough) ** 2))
        base = rng.uniform(0.05, 0.3, 3)[:, None, None, None]
        yield f"m{i}", np.where(grid.valid, base / np.pi + rng.uniform(0.5, 3) * spec, np.nan)


@pytest.mark.parametrize("domain", ["linear", "cosine", "log"])
def test_cwb_represents_its_own_corpus_to_the_precision(small_grid, rng, domain):
    corpus = list(_smooth_materials(small_grid, 6, rng))
    cwb = analyze(corpus, small_grid, precision=0.03, domain=domain)
    assert cwb.counts.shape == (6, 3)
    assert 0 < cwb.indices.size < cube_side(small_grid) ** 3
    assert sum(cwb.level_sizes().values()) == cwb.indices.size
    for _, values in corpus:
        # The union holds each member's own set, so each is represented at least as well.
        mapped = to_domain(values, small_grid, domain)
        back = to_domain(np.nan_to_num(project(values, cwb)), small_grid, domain)
        err = np.linalg.norm(back - mapped) / np.linalg.norm(mapped)
        assert err <= 0.03 + 1e-4


def test_smooth_wavelet_transform_round_trips(rng):
    t = Transform(16, "db2")
    x = rng.normal(size=(16, 16, 16)).astype(np.float32)
    np.testing.assert_allclose(t.inverse(t.forward(x)), x, atol=1e-4)
    with pytest.raises(ValueError, match="unknown wavelet"):
        Transform(16, "nope")


def test_many_precisions_in_one_pass_match_single_runs(small_grid, rng):
    from core.reconstruction.cwb import analyze_many

    corpus = list(_smooth_materials(small_grid, 4, rng))
    many = analyze_many(corpus, small_grid, precisions=(0.01, 0.03, 0.1))
    for a in many:
        single = analyze(corpus, small_grid, precision=a.precision)
        np.testing.assert_array_equal(a.indices, single.indices)
    sizes = [a.indices.size for a in many]
    assert sizes[0] > sizes[1] > sizes[2]  # looser precision, fewer coefficients
