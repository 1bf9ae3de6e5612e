"""CWB sampling points and the sparse solve."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from core import cwb_solve, plans
from core.brdf import TabulatedBrdf
from core.cwb import analyze
from core.errors import ConfigError
from core.reconstruct import reconstruct, sample
from core.wavelets import ihaar3


def _corpus(grid, rng, k=6):
    th, td, pd = grid.mesh()
    for i in range(k):
        r = rng.uniform(0.05, 0.3)
        spec = np.exp(-((th / r) ** 2)) * (1 + 0.3 * np.cos(2 * pd) * np.sin(td))
        colour = rng.uniform(0.5, 3, 3)[:, None, None, None]
        yield f"m{i}", np.where(grid.valid, 0.1 + colour * spec, np.nan)


@pytest.fixture
def analysis(small_grid, rng):
    return analyze(list(_corpus(small_grid, rng)), small_grid, precision=0.03)


def _box_means(f, rows, n):
    out = []
    for lev, pos in zip(rows.level, rows.pos, strict=True):
        s = n >> lev
        lo = pos * s
        out.append(f[lo[0] : lo[0] + s, lo[1] : lo[1] + s, lo[2] : lo[2] + s].mean())
    return np.array(out)


def test_one_equation_per_coefficient_and_well_conditioned(analysis):
    rows = cwb_solve.select_rows(analysis)
    indices = np.union1d([0], analysis.indices)
    assert rows.level.size == indices.size
    H = cwb_solve.design_matrix(rows, indices, analysis.n)
    assert H.shape == (indices.size, indices.size)
    # Local Hadamard blocks keep the system far from singular.
    assert np.linalg.cond(H.toarray()) < 1e3
    # Measured rows are distinct, valid bins.
    meas = rows.pos[rows.measured]
    assert np.unique(meas, axis=0).shape[0] == meas.shape[0]
    assert analysis.grid.valid[meas[:, 0], meas[:, 1], meas[:, 2]].all()


def test_design_matrix_is_the_mean_of_each_basis_function_over_each_row_box(analysis, rng):
    rows = cwb_solve.select_rows(analysis)
    indices = np.union1d([0], analysis.indices)
    n = analysis.n
    c = rng.normal(size=indices.size)
    cube = np.zeros(n**3)
    cube[indices] = c
    f = ihaar3(cube.reshape(n, n, n)).astype(np.float64)
    H = cwb_solve.design_matrix(rows, indices, n)
    g = _box_means(f, rows, n)
    np.testing.assert_allclose(H @ c, g, atol=1e-5)
    # ... so the solve recovers every coefficient from those equations.
    np.testing.assert_allclose(spla.splu(H.tocsc()).solve(g), c, atol=1e-4)


def test_reconstruction_from_the_plan_approaches_the_analysis_precision(analysis, small_grid, rng):
    plan = cwb_solve.build_plan(analysis, name="cwb-test")
    corpus = list(_corpus(small_grid, np.random.default_rng(20031)))
    truth = TabulatedBrdf(corpus[1][1])
    out = reconstruct("cwb", sample(truth, plan), plan=plan)
    v = small_grid.valid
    err = np.linalg.norm(out.values[:, v] - truth.values[:, v]) / np.linalg.norm(truth.values[:, v])
    assert err < 0.06
    assert np.isnan(out.values[:, ~v]).all()
    # Fewer measurements than bins, and fewer than coefficients (free zero rows).
    assert plan.bins.size < small_grid.valid.sum()
    assert plan.bins.size + plan.meta["free_rows"] == plan.meta["cwb_size"]


def test_plan_file_round_trip_keeps_the_solve(analysis, small_grid, tmp_path):
    plan = cwb_solve.build_plan(analysis)
    path = plan.save(tmp_path / "cwb.npz")
    back = plans.load(path)
    assert back.method == "cwb" and back.grid == small_grid
    np.testing.assert_array_equal(back.bins, plan.bins)
    np.testing.assert_array_equal(back.data["row_pos"], plan.data["row_pos"])
    truth = TabulatedBrdf(next(_corpus(small_grid, np.random.default_rng(5)))[1])
    a = reconstruct("cwb", sample(truth, plan), plan=plan)
    b = reconstruct("cwb", sample(truth, back), plan=back)
    np.testing.assert_array_equal(a.values, b.values)


def test_missing_plan_bins_and_wrong_plans_are_clear_errors(analysis, small_grid):
    plan = cwb_solve.build_plan(analysis)
    truth = TabulatedBrdf(next(_corpus(small_grid, np.random.default_rng(5)))[1])
    measured = sample(truth, plan)
    holes = measured.values.copy()
    holes[(slice(None), *small_grid.unravel(plan.bins[0]))] = np.nan
    with pytest.raises(ConfigError, match="needs every plan bin"):
        reconstruct("cwb", TabulatedBrdf(holes), plan=plan)
    with pytest.raises(ConfigError, match="not a CWB plan"):
        reconstruct("cwb", measured, plan=plans.dense(small_grid))
    with pytest.raises(ConfigError, match="needs its plan"):
        reconstruct("cwb", measured)
    with pytest.raises(ConfigError, match="unknown method"):
        reconstruct("nope", measured)
