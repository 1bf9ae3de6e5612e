"""Linear combination of corpus BRDFs: row selection and fitting."""

from __future__ import annotations

import numpy as np
import pytest

from core.lincomb import _unit_rows, condition, fit, select_rows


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
