"""The tables model's learned prior and its leave-one-out ridge."""

from __future__ import annotations

import numpy as np
import pytest

from core.errors import ConfigError
from core.reconstruction import tables_prior


def _kernel_fit_predict(X, b, o, lam, rho, train, test):
    C = np.where(o[:, None] == o[None, :], 1.0, rho)
    K = (X @ X.T) * C
    alpha = np.linalg.solve(K[np.ix_(train, train)] + lam * np.eye(train.size), b[train])
    return K[np.ix_(test, train)] @ alpha


def test_loo_residuals_equal_refits_without_each_row(rng):
    X = rng.normal(size=(25, 10))
    b = rng.normal(size=25)
    o = rng.integers(0, 3, 25)
    r = tables_prior.loo_residuals(X, b, o, 0.3, channel_correlation=0.9)
    for i in range(25):
        train = np.setdiff1d(np.arange(25), [i])
        pred = _kernel_fit_predict(X, b, o, 0.3, 0.9, train, np.array([i]))
        assert r[i] == pytest.approx(b[i] - pred[0], rel=1e-8)


def test_select_ridge_picks_the_least_leave_one_out_error(rng):
    X = rng.normal(size=(40, 30))
    o = rng.integers(0, 3, 40)
    b = X @ rng.normal(size=30) * 0.2 + rng.normal(size=40)  # noisy: a large ridge wins
    grid = (1e-6, 1e-3, 1e-1, 1.0)
    chosen = tables_prior.select_ridge(X, b, o, channel_correlation=0.5, grid=grid)
    scale = np.sum(X**2) / (3 * X.shape[1])
    scores = [
        np.sum(tables_prior.loo_residuals(X, b, o, r * scale, channel_correlation=0.5) ** 2)
        for r in grid
    ]
    assert chosen == grid[int(np.argmin(scores))] and chosen >= 1e-1
    exact = X @ rng.normal(size=30)  # noiseless, more unknowns than rows: the least ridge
    assert tables_prior.select_ridge(X, exact, o, channel_correlation=0.5, grid=grid) == 1e-6


def test_loo_coefficients_rebuild_a_material_the_others_span(rng):
    T = rng.lognormal(size=(12, 2000))  # four materials' three tables
    T[0:3] = rng.uniform(size=(3, 6)) @ T[6:]  # material 0: a mix of materials 2 and 3
    W = tables_prior.loo_coefficients(T @ T.T)
    assert (W[0:3, 0:3] == 0).all() and (W[3:6, 3:6] == 0).all()  # never its own tables
    unit = T / np.linalg.norm(T, axis=1, keepdims=True)
    np.testing.assert_allclose(W[0:3] @ unit, unit[0:3], atol=1e-4)
    assert np.linalg.norm(W[3:6] @ unit - unit[3:6]) > 0.1  # material 1 is no mix


def test_prior_factor_is_the_mixed_loo_covariance(tmp_path):
    from core.grid import Grid
    from core.materials import corpus

    corp = corpus.build("synthetic:6", tmp_path / "c", grid=Grid(8, 8, 16))
    W = tables_prior.loo_coefficients(tables_prior.table_gram(corp)[0])
    S = W.T @ W / W.shape[0]
    for mix in (0.0, 0.5, 1.0):
        F = tables_prior.prior_factor(corp, mix=mix)
        want = mix * S + (1 - mix) * np.trace(S) / S.shape[0] * np.eye(S.shape[0])
        np.testing.assert_allclose(F @ F.T, want, atol=1e-10 * np.trace(S))
    with pytest.raises(ConfigError, match="prior mix"):
        tables_prior.prior_factor(corp, mix=1.5)


def test_nearest_material_finds_the_scaled_material_behind_the_rows(rng):
    X = rng.normal(size=(30, 20))
    o = rng.integers(0, 3, 30)
    own = rng.lognormal(size=(30, 6))
    b = 1.7 * own[:, 4] + 0.01 * rng.normal(size=30)
    m, s = tables_prior.nearest_material(X, own, b, o, 0.1, channel_correlation=0.9)
    assert m == 4 and s == pytest.approx(1.7, rel=0.02)
    # The chosen material leaves the least generalised residual rᵀ(K + λI)⁻¹r.
    K = (X @ X.T) * np.where(o[:, None] == o[None, :], 1.0, 0.9) + 0.1 * np.eye(30)
    inv = np.linalg.inv(K)
    resid = []
    for k in range(6):
        t = own[:, k]
        r = b - (t @ inv @ b) / (t @ inv @ t) * t
        resid.append(r @ inv @ r)
    assert int(np.argmin(resid)) == m
    assert tables_prior.nearest_material(X, own * 0, b, o, 0.1, channel_correlation=0.9) == (
        -1,
        0.0,
    )
    # A material that explains the rows only with a negative scale is never the trend.
    flipped = own.copy()
    flipped[:, 4] *= -1
    m, s = tables_prior.nearest_material(X, flipped, b, o, 0.1, channel_correlation=0.9)
    assert m != 4 and s > 0
    assert tables_prior.nearest_material(X, -own, b, o, 0.1, channel_correlation=0.9) == (-1, 0.0)
