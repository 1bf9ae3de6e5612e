"""CWB sampling points and the sparse solve."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from core import metrics, plans
from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.grid import Grid
from core.materials import corpus
from core.reconstruction import cwb_solve
from core.reconstruction.cwb import analyze, residual_energy, residual_mean, residual_stats
from core.reconstruction.reconstruct import reconstruct, sample
from core.reconstruction.wavelets import ihaar3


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
    assert np.isnan(out.values[:, ~out.grid.reachable]).all()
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


def test_wrong_plans_and_an_empty_channel_are_clear_errors(analysis, small_grid):
    plan = cwb_solve.build_plan(analysis)
    truth = TabulatedBrdf(next(_corpus(small_grid, np.random.default_rng(5)))[1])
    measured = sample(truth, plan)
    no_green = measured.values.copy()
    no_green[1] = np.nan
    with pytest.raises(ConfigError, match="nothing measured in channel G"):
        reconstruct("cwb", TabulatedBrdf(no_green), plan=plan)
    with pytest.raises(ConfigError, match="not a CWB plan"):
        reconstruct("cwb", measured, plan=plans.dense(small_grid))
    with pytest.raises(ConfigError, match="needs its plan"):
        reconstruct("cwb", measured)
    with pytest.raises(ConfigError, match="unknown method"):
        reconstruct("nope", measured)


def test_the_papers_collapse_needs_a_cube_of_16_and_says_so(rng):
    tiny = Grid(4, 4, 8)  # an 8³ cube: a 16³ collapse has no cells to read
    plan = cwb_solve.build_plan(analyze(list(_corpus(tiny, rng)), tiny, precision=0.03))
    measured = sample(TabulatedBrdf(next(_corpus(tiny, rng))[1]), plan)
    assert np.all(np.isfinite(reconstruct("cwb", measured, plan=plan).values[:, tiny.valid]))
    with pytest.raises(ConfigError, match="16³ collapse; this grid's cube is 8³"):
        reconstruct("cwb", measured, plan=plan, low_levels="collapse")


@pytest.fixture
def score(analysis, small_grid, rng):
    return residual_energy(list(_corpus(small_grid, rng)), analysis)


def test_residual_energy_is_the_corpus_share_outside_the_cwb(analysis, small_grid, score):
    assert score.shape == small_grid.shape
    assert (score >= 0).all() and (score[~small_grid.valid] == 0).all()
    # Each of the 6 × 3 tables leaves at most precision² of its energy outside the CWB.
    assert 0 < score.sum() <= 18 * 0.03**2


def test_scored_positions_keep_the_system_square_well_conditioned_and_exact(analysis, score, rng):
    rows = cwb_solve.select_rows(analysis, score=score)
    indices = np.union1d([0], analysis.indices)
    H = cwb_solve.design_matrix(rows, indices, analysis.n)
    assert H.shape == (indices.size, indices.size)
    assert np.linalg.cond(H.toarray()) < 1e3
    meas = rows.pos[rows.measured]
    assert np.unique(meas, axis=0).shape[0] == meas.shape[0]
    assert analysis.grid.valid[tuple(meas.T)].all()
    # A table inside the CWB span is recovered exactly from its values at the scored bins.
    n = analysis.n
    c = rng.normal(size=indices.size)
    cube = np.zeros(n**3)
    cube[indices] = c
    f = ihaar3(cube.reshape(n, n, n)).astype(np.float64)
    np.testing.assert_allclose(spla.splu(H.tocsc()).solve(_box_means(f, rows, n)), c, atol=1e-4)


def test_scored_positions_take_the_least_score_in_the_same_boxes(analysis, small_grid, rng):
    centre = cwb_solve.select_rows(analysis)
    noise = rng.uniform(size=small_grid.shape)
    scored = cwb_solve.select_rows(analysis, score=noise)
    # The tree walk does not depend on the score, so row i stands for the same box in both;
    # the scored row takes that box's least-score bin, the centre row some bin of it.
    np.testing.assert_array_equal(scored.level, centre.level)
    np.testing.assert_array_equal(scored.measured, centre.measured)
    a, b = scored.pos[scored.measured], centre.pos[centre.measured]
    assert (noise[tuple(a.T)] <= noise[tuple(b.T)]).all()
    assert (a != b).any(axis=1).sum() > 50  # most rows are single bins, the rest move
    # Deterministic, and a constant score ties everywhere: the centre rule.
    again = cwb_solve.select_rows(analysis, score=noise)
    np.testing.assert_array_equal(again.pos, scored.pos)
    flat = cwb_solve.select_rows(analysis, score=np.ones(small_grid.shape))
    np.testing.assert_array_equal(flat.pos, centre.pos)


def test_scored_positions_stay_inside_the_measurable_bins(analysis, small_grid, score):
    measurable = small_grid.valid.copy()
    measurable[:, :, small_grid.n_pd // 2 :] = False  # a rig that reaches half of φd
    plan = cwb_solve.build_plan(analysis, measurable=measurable, score=score)
    i, j, k = small_grid.unravel(plan.bins)
    assert measurable[i, j, k].all()
    assert plan.meta["positions"] == "score"
    assert plan.bins.size + plan.meta["free_rows"] == plan.meta["cwb_size"]


def test_a_score_of_the_wrong_shape_or_with_nan_is_a_clear_error(analysis, small_grid):
    with pytest.raises(ConfigError, match="sample score has shape"):
        cwb_solve.select_rows(analysis, score=np.zeros((2, 2, 2)))
    bad = np.zeros(small_grid.shape)
    bad[small_grid.valid] = np.nan
    with pytest.raises(ConfigError, match="finite"):
        cwb_solve.select_rows(analysis, score=bad)


@pytest.fixture
def prior(analysis, small_grid, rng):
    return residual_mean(list(_corpus(small_grid, rng)), analysis)


def test_the_mean_residual_is_the_per_table_mean_of_residuals(analysis, small_grid, rng):
    # residual_mean uses linearity (one transform); residual_stats does it table by table.
    corpus = list(_corpus(small_grid, rng))
    slow = residual_stats(corpus, [analysis])[0][1]
    fast = residual_mean(corpus, analysis)
    # Both sides run float32 transforms; the tolerance is their rounding, far below the values.
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-4 * np.abs(slow).max())
    assert np.abs(slow).max() > 0


def _rel(out, truth, grid):
    v = grid.valid
    return np.linalg.norm(out.values[:, v] - truth.values[:, v]) / np.linalg.norm(
        truth.values[:, v]
    )


def test_a_corpus_prior_outside_the_cwb_lowers_the_error_of_a_held_out_material(
    analysis, small_grid, prior, tmp_path
):
    assert prior.shape == small_grid.shape and (prior[~small_grid.valid] == 0).all()
    plain = cwb_solve.build_plan(analysis)
    plan = plans.load(cwb_solve.build_plan(analysis, prior=prior).save(tmp_path / "cwb.npz"))
    assert plan.meta["prior"] and not plain.meta["prior"]
    np.testing.assert_array_equal(plan.bins, plain.bins)  # the same samples
    errs = {}
    for seed in (5, 6, 7):
        truth = TabulatedBrdf(next(_corpus(small_grid, np.random.default_rng(seed)))[1])
        measured = sample(truth, plan)
        with_prior = reconstruct("cwb", measured, plan=plan)
        zero = reconstruct("cwb", measured, plan=plan, outside="zero")
        assert with_prior.meta["outside"] == "prior" and zero.meta["outside"] == "zero"
        # outside="zero" is the paper's solve, identical to a plan without a prior.
        np.testing.assert_array_equal(zero.values, reconstruct("cwb", measured, plan=plain).values)
        errs[seed] = (_rel(with_prior, truth, small_grid), _rel(zero, truth, small_grid))
        # The weight shrinks the prior toward the paper's 0.
        none = reconstruct("cwb", measured, plan=plan, prior_weight=0.0)
        np.testing.assert_allclose(none.values, zero.values, atol=1e-6, equal_nan=True)
    assert all(p < z for p, z in errs.values()), errs


def test_a_bad_prior_or_outside_option_is_a_clear_error(analysis, small_grid):
    with pytest.raises(ConfigError, match="prior must be finite"):
        cwb_solve.build_plan(analysis, prior=np.zeros((2, 2, 2)))
    plan = cwb_solve.build_plan(analysis)
    truth = TabulatedBrdf(next(_corpus(small_grid, np.random.default_rng(5)))[1])
    with pytest.raises(ConfigError, match="outside must be prior or zero"):
        reconstruct("cwb", sample(truth, plan), plan=plan, outside="mean")
    with pytest.raises(ConfigError, match="prior_weight must be in"):
        reconstruct("cwb", sample(truth, plan), plan=plan, prior_weight=2.0)


# -- plan bins without a value: unknowns for the solve, not refusals and not zeros ---------------


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    """A 3 % CWB plan with its prior from 12 synthetic materials at 16×16×32, and 4 unseen ones."""
    grid = Grid(16, 16, 32)
    c = corpus.build("synthetic:16", tmp_path_factory.mktemp("corpus") / "c", grid=grid)
    train = [(n, c.values[i]) for i, n in enumerate(c.names[:12])]
    a = analyze(train, grid, precision=0.03)
    plan = cwb_solve.build_plan(a, prior=residual_mean(train, a))
    return plan, [c.brdf(n) for n in c.names[12:]]


def _holed(truth, bins, fraction, rng):
    """``truth`` with NaN in every channel at ``fraction`` of ``bins`` (a MERL file's −1)."""
    gone = rng.choice(bins, round(fraction * bins.size), replace=False)
    values = truth.values.reshape(3, -1).copy()
    values[:, gone] = np.nan
    return TabulatedBrdf(values.reshape(truth.values.shape), name=truth.name), gone


@pytest.mark.parametrize("fraction", [0.01, 0.05])
def test_missing_plan_bins_cost_little_next_to_the_complete_data(held_out, fraction):
    plan, truths = held_out
    rng = np.random.default_rng(20031)
    for truth in truths:
        complete = reconstruct("cwb", sample(truth, plan), plan=plan)
        assert complete.meta["missing_bins"] == 0 and "missing_fill" not in complete.meta
        base = metrics.relative_rms(complete, truth)
        for _ in range(3):
            holed, gone = _holed(truth, plan.bins, fraction, rng)
            est = reconstruct("cwb", sample(holed, plan), plan=plan)
            assert est.meta["missing_bins"] == gone.size > 0
            assert est.meta["plan_bins"] == plan.bins.size
            assert np.all(np.isfinite(est.values[:, plan.grid.valid]))
            # Scored as `brdflab evaluate` scores it: on the bins the truth has.
            err = metrics.relative_rms(est, holed)
            assert err <= 1.5 * base, (truth.name, fraction, err, base)  # measured: ≤ 1.06
            # The missing bins were unknowns to estimate, not zeros.
            at, want = est.values.reshape(3, -1)[:, gone], truth.values.reshape(3, -1)[:, gone]
            assert np.linalg.norm(at - want) < 0.05 * np.linalg.norm(want), truth.name


def test_a_missing_bin_is_interpolated_along_phi_d_and_pull_pushed_where_its_row_is_empty(
    small_grid, monkeypatch
):
    th, td, pd = small_grid.mesh()
    one = np.where(small_grid.valid, 1.0 + th + 2 * td + 0.1 * np.cos(2 * pd), np.nan)
    truth = np.stack([one, 2 * one, 3 * one])
    values = truth.copy()
    values[:, 3, 4, 10] = np.nan  # a gap of one in a full row
    values[1, 3, 5, 20] = np.nan  # green only
    values[:, 6, 2, :] = np.nan  # a whole row, so nothing along φd
    voxels = np.array([[3, 4, 10], [3, 5, 20], [3, 5, 21], [6, 2, 7]])
    got, missing, pulled = cwb_solve.fill_missing(TabulatedBrdf(values), voxels)
    np.testing.assert_array_equal(missing, [[1, 0, 0, 1], [1, 1, 0, 1], [1, 0, 0, 1]])
    assert pulled == 1
    # Between its φd neighbours (a cosine of φd: the chord, within its curvature) ...
    np.testing.assert_allclose(got[:, :3], truth[:, [3, 3, 3], [4, 5, 5], [10, 20, 21]], rtol=2e-3)
    # ... and pull-push's estimate where the row has nothing.
    assert np.all(np.isfinite(got[:, 3])) and np.all(got[:, 3] > 0)
    np.testing.assert_allclose(got[:, 3], truth[:, 6, 2, 7], rtol=0.15)
    # Done in chunks (bounded memory), the same values.
    monkeypatch.setattr(cwb_solve, "_FILL_CHUNK", 2)
    again, _, _ = cwb_solve.fill_missing(TabulatedBrdf(values), voxels)
    np.testing.assert_array_equal(again, got)


def test_a_missing_bin_counts_once_whatever_channels_it_lacks(held_out):
    plan, truths = held_out
    measured = sample(truths[0], plan)
    values = measured.values.reshape(3, -1).copy()
    values[1, plan.bins[:4]] = np.nan  # green only
    values[:, plan.bins[4:6]] = np.nan  # all three
    est = reconstruct("cwb", TabulatedBrdf(values.reshape(measured.values.shape)), plan=plan)
    assert est.meta["missing_bins"] == 6
    assert est.meta["missing_fill"].startswith("phi_d interpolation")
    # Red and blue of the green-only bins are the measured values, exactly.
    r = est.values.reshape(3, -1)[[0, 2]][:, plan.bins[:4]]
    np.testing.assert_allclose(r, values[[0, 2]][:, plan.bins[:4]], rtol=1e-5)
