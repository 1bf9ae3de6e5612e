"""The linear combination's models and their fits (Matusik et al. 2003, section 7).

:data:`MODELS`: ``materials`` (the paper's: one coefficient per corpus material, shared by R, G, B;
:func:`fit`, :func:`combine`), ``tables`` (each output channel a combination of all 3·M (material,
channel) tables, a MAP fit under a Gaussian prior; :func:`fit_tables`, :func:`combine_tables`) and
``tables-squared`` (the tables and their squares as atoms). :func:`fit_tables_model` is the tables
models' whole fit of a set of rows: the ridge (a number or :data:`LOO`), the trend, the MAP solve.
The method that uses them is ``core.reconstruction.lincomb``; measurements that chose the defaults
are in ``docs/study-lincomb-pca.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core.compiled import kernel
from core.errors import ConfigError
from core.reconstruction.tables_prior import (
    kernel_eig,
    nearest_material,
    ridge_scale,
    select_ridge,
)

#: Linear models of a new BRDF (see the module notes).
MODELS = ("materials", "tables", "tables-squared")
#: The models whose unknowns are per-channel atom coefficients (:func:`fit_tables`); with
#: ``tables-squared`` the atoms are the tables and their squares.
TABLE_MODELS = ("tables", "tables-squared")
#: Default relative ridge of the tables fit, and the prior correlation of the three channels'
#: coefficients: chosen by leave-one-out over corpus materials (``docs/study-lincomb-pca.md``).
TABLES_RIDGE = 1e-5
CHANNEL_CORRELATION = 0.999
#: A ridge that is chosen per fit by leave-one-out (``core.reconstruction.tables_prior``).
LOO = "loo"
#: Means of the tables models' prior: 0, or the corpus material that, scaled, best explains the
#: rows (``core.reconstruction.tables_prior.nearest_material``).
TRENDS = ("none", "material")


def check_ridge(ridge: float | str) -> float | str:
    """A ridge option checked: a float ≥ 0 or :data:`LOO`."""
    if ridge == LOO:
        return LOO
    try:
        value = float(ridge)
    except (TypeError, ValueError):
        value = -1.0
    if not value >= 0:
        raise ConfigError(f"ridge must be a number ≥ 0 or {LOO!r}, got {ridge!r}")
    return value


def fit(X: np.ndarray, b: np.ndarray, *, ridge: float = 0.0) -> np.ndarray:
    """Coefficients c minimising ‖X c − b‖² + ridge·‖X‖²_F/m·‖c‖².

    Parameters
    ----------
    X : ndarray, shape (n, m)
        Corpus values at the measured constraints.
    b : ndarray, shape (n,) or (n, k)
        Measured values at the same constraints (k right-hand sides).
    ridge : float, keyword-only
        0 gives the paper's pseudo-inverse solution; > 0 a ridge-regularised one,
        relative to the mean squared column norm so it does not depend on units.

    Returns
    -------
    ndarray, shape (m,) or (m, k)
    """
    X = np.asarray(X, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if ridge <= 0:
        return np.linalg.pinv(X) @ b
    lam = ridge * np.sum(X**2) / X.shape[1]
    return np.linalg.solve(X.T @ X + lam * np.eye(X.shape[1]), X.T @ b)


def combine(corpus: Any, coefficients: np.ndarray) -> np.ndarray:
    """Σₘ cₘ Pₘ over the whole table: one float32 matrix-vector product (~0.3 s at MERL size).

    The corpus is float32, so is the product: errors are ~1e-7 relative to Σₘ |cₘ Pₘ|, far
    below any measurement's.

    Parameters
    ----------
    corpus : Corpus
    coefficients : ndarray, shape (n_materials,)

    Returns
    -------
    ndarray, shape (3, n_th, n_td, n_pd), float64, 1/sr (0 at invalid bins).
    """
    c = np.asarray(coefficients, dtype=np.float32)
    out = c @ corpus.values.reshape(len(corpus), -1)
    return out.astype(np.float64).reshape(3, *corpus.grid.shape)


def fit_tables(
    A: np.ndarray,
    b: np.ndarray,
    channels: np.ndarray,
    norms: np.ndarray,
    *,
    ridge: float = TABLES_RIDGE,
    channel_correlation: float = CHANNEL_CORRELATION,
    prior: np.ndarray | None = None,
    whitened: np.ndarray | None = None,
) -> np.ndarray:
    """Per-channel table coefficients W (3, 3·M) of the MAP fit f_o(row) ≈ W_o · a_row.

    With u_o = W_o·norms (the coefficients of the unit-norm tables) the prior is Gaussian,
    Cov(u_o, u_o') = τ²·C_oo' I with C = ρ·11ᵀ + (1 − ρ)·I: every channel is a combination of
    all tables, and the three channels' combinations are alike (ρ = ``channel_correlation``),
    so a sample of one channel informs the others. The MAP estimate minimises
    Σ_o ‖X_o u_o − b_o‖² + λ Σ_oo' (C⁻¹)_oo' u_oᵀ u_o', X_o the rows of channel o with unit-norm
    tables, λ = ``ridge`` × Σ‖X‖²_F / (3·3M) (the noise-to-prior ratio relative to the data's
    scale). Solved in the dual (n × n kernel (X Xᵀ)∘C[o_i, o_j]) when there are fewer rows than
    unknowns, else in the primal (3·3M unknowns). With a ``prior`` factor F the prior is
    Cov(u_o, u_o') = τ²·C_oo' F Fᵀ instead: the rows X F are fitted and u_o = F u'_o.

    Parameters
    ----------
    A : ndarray, shape (n, 3·M)
        Corpus tables at the rows' bins (already multiplied by any row weights), 1/sr.
    b : ndarray, shape (n,)
        Measured values (with the same row weights), 1/sr.
    channels : ndarray of int, shape (n,)
        Output channel of each row, 0–2.
    norms : ndarray, shape (3·M,)
        Table norms (``core.reconstruction.lincomb_rows.bin_leverage``); the prior is on
        W·norms.
    ridge : float, keyword-only
        0 gives the least-squares (pseudo-inverse) solution of each channel on its own rows.
    channel_correlation : float, keyword-only
        ρ in [0, 1): 0 fits the channels independently.
    prior : ndarray, shape (3·M, 3·M), or None, keyword-only
        F of the prior covariance F Fᵀ (``core.reconstruction.tables_prior.prior_factor``); None: I.
    whitened : ndarray, shape (n, q), or None, keyword-only
        (A / norms) @ F when the caller has it already (it is the costly product); ignored
        without a prior.

    Returns
    -------
    ndarray of float64, shape (3, 3·M). Without a prior (``ridge=0``) a channel without rows
    gets zeros; with one it is predicted from the other channels' rows.
    """
    if not 0.0 <= channel_correlation < 1.0:
        raise ConfigError(f"channel correlation must lie in [0, 1), got {channel_correlation}")
    X = np.asarray(A, dtype=np.float64) / norms[None, :]
    if prior is not None:  # fit the whitened rows X F, then map back: u_o = F u'_o
        F = np.asarray(prior, dtype=np.float64)
        ones = np.ones(F.shape[1])
        XF = X @ F if whitened is None else np.asarray(whitened, dtype=np.float64)
        U = fit_tables(XF, b, channels, ones, ridge=ridge, channel_correlation=channel_correlation)
        return U @ F.T / norms
    b = np.asarray(b, dtype=np.float64)
    o = np.asarray(channels, dtype=np.intp)
    n, p = X.shape
    lam = ridge * ridge_scale(X)
    U = np.zeros((3, p))
    if lam <= 0:
        for c in range(3):
            if (sel := o == c).any():
                U[c] = np.linalg.lstsq(X[sel], b[sel], rcond=None)[0]
        return U / norms
    C = np.full((3, 3), channel_correlation) + (1.0 - channel_correlation) * np.eye(3)
    if n < 3 * p:
        K = (X @ X.T) * C[o[:, None], o[None, :]]
        alpha = np.linalg.solve(K + lam * np.eye(n), b)
        for c in range(3):  # u_c = Σ_i α_i C[c, o_i] x_i
            U[c] = (alpha * C[c, o]) @ X
        return U / norms
    Cinv = np.linalg.inv(C)
    N = np.kron(lam * Cinv, np.eye(p))
    rhs = np.zeros(3 * p)
    for c in range(3):
        sel = o == c
        N[c * p : (c + 1) * p, c * p : (c + 1) * p] += X[sel].T @ X[sel]
        rhs[c * p : (c + 1) * p] = X[sel].T @ b[sel]
    return np.linalg.solve(N, rhs).reshape(3, p) / norms


def combine_tables(corpus: Any, W: np.ndarray, *, chunk: int = 1 << 15) -> np.ndarray:
    """f_o = Σₜ W_o,ₜ Aₜ over the whole table: one float32 (3, 3M) × (3M, size) product.

    With W of shape (3, 6M) the atoms are the tables and their squares
    (``core.reconstruction.tables_prior.atoms``): one compiled pass
    (``core.reconstruction._combine_kernel``), or with
    ``BRDFLAB_NUMBA=0`` squares formed chunk by chunk.

    Returns
    -------
    ndarray, shape (3, n_th, n_td, n_pd), float64, 1/sr (0 at invalid bins).
    """
    flat = corpus.values.reshape(3 * len(corpus), -1)
    W = np.asarray(W, dtype=np.float32)
    p = flat.shape[0]
    if W.shape[1] == p:
        out = W @ flat
    elif (compiled := kernel("reconstruction._combine_kernel")) is not None:
        out = np.empty((3, flat.shape[1]), dtype=np.float32)
        W64 = W.astype(np.float64)
        compiled.combine_squares(np.asarray(flat), W64[:, :p].copy(), W64[:, p:].copy(), out)
    else:
        out = np.empty((3, flat.shape[1]), dtype=np.float32)
        square = np.empty((p, chunk), dtype=np.float32)
        for s in range(0, flat.shape[1], chunk):
            block = np.asarray(flat[:, s : s + chunk])
            sq = square[:, : block.shape[1]]
            np.multiply(block, block, out=sq)
            out[:, s : s + chunk] = W[:, :p] @ block + W[:, p:] @ sq
    return out.astype(np.float64).reshape(3, *corpus.grid.shape)


def fit_tables_model(
    A: np.ndarray,
    b: np.ndarray,
    channels: np.ndarray,
    norms: np.ndarray,
    *,
    n_materials: int,
    ridge: float | str = LOO,
    channel_correlation: float = CHANNEL_CORRELATION,
    prior: np.ndarray | None = None,
    trend: str = "none",
) -> tuple[np.ndarray, float, int, float]:
    """The tables models' fit of weighted rows: the ridge, the trend, then :func:`fit_tables`.

    With fewer rows than unknowns (the dual) a ridge of :data:`LOO` is chosen by leave-one-out
    (``core.reconstruction.tables_prior.select_ridge``), and ``trend="material"`` centres the
    prior on the corpus material that, scaled, best explains the rows
    (``core.reconstruction.tables_prior.nearest_material``) and fits only the rest. With more
    rows than unknowns :data:`LOO` falls back to :data:`TABLES_RIDGE` and there is no trend.
    Both share one decomposition of the rows' kernel in the prior's whitened coordinates.

    Parameters
    ----------
    A, b, channels, norms, channel_correlation, prior
        As for :func:`fit_tables`.
    n_materials : int, keyword-only
        M: column ``3·m + c`` of ``A`` is material m's channel c.
    ridge : float or "loo", keyword-only
    trend : {"none", "material"}, keyword-only

    Returns
    -------
    W : ndarray of float64, shape (3, q)
        The coefficients, the trend's included.
    ridge : float
        The relative ridge used.
    material : int
        The trend material's index, or -1 for none.
    scale : float
        Its scale (0.0 for none).
    """
    X = A
    dual = b.size < 3 * X.shape[1]
    white = eig = None
    if dual and (ridge == LOO or trend == "material"):
        # The rows in the prior's whitened coordinates and their kernel's eigenvectors,
        # shared by the ridge's choice and the trend's.
        white = X / norms if prior is None else (X / norms) @ prior
        eig = kernel_eig(white, channels, channel_correlation=channel_correlation)
    if ridge == LOO:
        ridge = (
            select_ridge(white, b, channels, channel_correlation=channel_correlation, eig=eig)
            if dual
            else TABLES_RIDGE
        )
    m, s = -1, 0.0
    if trend == "material" and dual and ridge > 0:
        # Column 3·m + c of X is material m's channel c: each row's own-channel table.
        own = X[np.arange(b.size)[:, None], 3 * np.arange(n_materials) + channels[:, None]]
        lam = ridge * ridge_scale(white)
        m, s = nearest_material(
            white, own, b, channels, lam, channel_correlation=channel_correlation, eig=eig
        )
        if m >= 0:
            b = b - s * own[:, m]
    W = fit_tables(
        X,
        b,
        channels,
        norms,
        ridge=ridge,
        channel_correlation=channel_correlation,
        prior=prior,
        whitened=white,
    )
    if m >= 0:
        W[np.arange(3), 3 * m + np.arange(3)] += s
    return W, ridge, m, s
