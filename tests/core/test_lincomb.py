"""Linear combination of corpus BRDFs: row selection and fitting."""

from __future__ import annotations

import numpy as np
import pytest

from core import corpus, lincomb, metrics, plans
from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.grid import Grid
from core.lincomb import _unit_rows, condition, fit, select_rows
from core.reconstruct import reconstruct, sample


@pytest.fixture
def corpus_matrix(rng):
    # A peaky corpus: a few rows are orders of magnitude larger, like a specular peak.
    P = rng.lognormal(size=(4000, 12))
    P[:40] *= 1e3
    return P


def test_swaps_lower_the_condition_number(corpus_matrix, rng):
    seen = []
    rows = select_rows(
        corpus_matrix, 60, swaps=150, rng=rng, progress=lambda d, t, c: seen.append(c)
    )
    assert rows.shape == (60,) and np.unique(rows).size == 60
    assert seen == sorted(seen, reverse=True)  # swaps are kept only when they help
    start = condition(_unit_rows(corpus_matrix[np.random.default_rng(0).choice(4000, 60)]))
    assert condition(_unit_rows(corpus_matrix[rows])) < start


def test_fit_recovers_exact_combination(corpus_matrix, rng):
    c_true = rng.uniform(-0.5, 1.0, 12)
    rows = select_rows(corpus_matrix, 40, swaps=50, rng=rng)
    X = corpus_matrix[rows]
    np.testing.assert_allclose(fit(X, X @ c_true), c_true, rtol=1e-8)
    ridge = fit(X, X @ c_true, ridge=1e-12)
    np.testing.assert_allclose(ridge, c_true, rtol=1e-3)


def test_ridge_shrinks_noisy_fits(corpus_matrix, rng):
    X = corpus_matrix[rng.choice(4000, 30, replace=False)]
    b = X @ np.ones(12) + rng.normal(scale=5.0, size=30)
    assert np.linalg.norm(fit(X, b, ridge=1.0)) < np.linalg.norm(fit(X, b))


def test_too_few_rows_is_an_error(corpus_matrix, rng):
    with pytest.raises(ValueError, match="at least as many rows"):
        select_rows(corpus_matrix, 5, rng=rng)


# -- plans and the reconstruction method on a small synthetic corpus ------------------------------

SMALL = Grid(16, 16, 32)  # the conftest ``small_grid``, at module scope


@pytest.fixture(scope="module")
def small_corpus(tmp_path_factory):
    return corpus.build("synthetic:12", tmp_path_factory.mktemp("c") / "c", grid=SMALL)


def _combination(corp, c: np.ndarray) -> TabulatedBrdf:
    values = c @ np.asarray(corp.values, dtype=np.float64).reshape(len(corp), -1)
    values = np.where(corp.grid.valid, values.reshape(3, *corp.grid.shape), np.nan)
    return TabulatedBrdf(values, name="mix")


def test_exact_combination_is_recovered_from_its_plan(small_corpus, rng):
    plan = lincomb.build_plan(small_corpus, 60, swaps=30, pool=5000, rng=rng, name="lc60")
    assert plan.n_samples == 60 and plan.method == "lincomb"
    assert plan.grid.valid.ravel()[plan.bins].all()
    assert plan.meta["corpus"] == small_corpus.identity and plan.meta["n"] == 60
    assert np.isfinite(plan.meta["condition"])
    c_true = rng.uniform(0.0, 0.3, len(small_corpus))
    truth = _combination(small_corpus, c_true)
    est = reconstruct("lincomb", sample(truth, plan), plan=plan, corpus=small_corpus)
    np.testing.assert_allclose(est.meta["coefficients"], c_true, rtol=1e-8, atol=1e-10)
    assert metrics.relative_rms(est, truth) < 1e-6  # the float32 corpus product
    assert np.isnan(est.values[:, ~SMALL.valid]).all()


def test_swaps_lower_the_plan_condition(small_corpus):
    none = lincomb.build_plan(small_corpus, 40, pool=5000, rng=np.random.default_rng(3))
    some = lincomb.build_plan(
        small_corpus, 40, swaps=60, screen=256, pool=5000, rng=np.random.default_rng(3)
    )
    assert some.meta["condition"] < none.meta["condition"]


def test_plan_round_trip_keeps_rows_and_weights(small_corpus, rng, tmp_path):
    plan = lincomb.build_plan(small_corpus, 30, pool=3000, rng=rng, name="lc30")
    back = plans.load(plan.save(tmp_path / "lc30.npz"))
    np.testing.assert_array_equal(lincomb.plan_rows(back), lincomb.plan_rows(plan))
    np.testing.assert_array_equal(back.data["weights"], plan.data["weights"])
    assert back.meta["corpus_names"] == list(small_corpus.names)


def test_noise_raises_error_gracefully_and_ridge_shrinks(small_corpus, rng):
    plan = lincomb.build_plan(small_corpus, 80, pool=5000, rng=rng)
    truth = _combination(small_corpus, rng.uniform(0.0, 0.3, len(small_corpus)))
    errs = []
    for noise in (0.0, 0.01, 0.03):
        m = sample(truth, plan, noise=noise, rng=np.random.default_rng(1))
        est = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus)
        errs.append(metrics.relative_rms(est, truth))
    assert errs[0] < 1e-6 < errs[1] < errs[2] < 1.0
    m = sample(truth, plan, noise=0.03, rng=np.random.default_rng(1))
    plain = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus)
    shrunk = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus, ridge=1.0)
    assert np.linalg.norm(shrunk.meta["coefficients"]) < np.linalg.norm(plain.meta["coefficients"])


def test_without_a_plan_fits_every_measured_row(small_corpus, rng):
    truth = _combination(small_corpus, rng.uniform(0.0, 0.3, len(small_corpus)))
    est = lincomb.lincomb_method(truth, corpus=small_corpus, weighting="unit")
    assert metrics.relative_rms(est, truth) < 1e-6


def test_corpus_mismatch_and_bad_options_are_config_errors(small_corpus, rng):
    plan = lincomb.build_plan(small_corpus, 20, pool=2000, rng=rng)
    plan.meta["corpus"] = "0" * 64
    truth = small_corpus.brdf(0)
    with pytest.raises(ConfigError, match="made from corpus"):
        lincomb.lincomb_method(sample(truth, plan), plan=plan, corpus=small_corpus)
    with pytest.raises(ConfigError, match="needs a corpus"):
        lincomb.lincomb_method(truth, corpus=None)
    with pytest.raises(ConfigError, match="weighting"):
        lincomb.lincomb_method(truth, corpus=small_corpus, weighting="bogus")
    with pytest.raises(ConfigError, match="scaling"):
        lincomb.build_plan(small_corpus, 20, scaling="bogus", rng=rng)
