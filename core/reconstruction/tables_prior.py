"""The tables models' prior and ridge: learned from the corpus, chosen on the measured rows.

The tables models (``core.reconstruction.lincomb_fit``) write each output channel as a
combination u of the unit-norm corpus atoms (:func:`atoms`: the 3·M tables, and with
``tables-squared`` their squares), and with few rows the fit leans on a Gaussian prior on u.
:func:`prior_factor` learns its covariance from how the corpus's own tables are combined: each
material's tables fitted by least squares over every valid bin from the *other* materials' atoms
(:func:`loo_coefficients`), the covariance of those coefficient vectors shrunk towards the
isotropic prior by ``1 − mix``. :func:`select_ridge` chooses the relative ridge per fit from
:data:`RIDGE_GRID` by exact leave-one-out residuals of the measured rows, in closed form from one
eigendecomposition of the kernel (:func:`kernel_eig`); :func:`nearest_material` picks the corpus
material that, scaled, best explains the rows, to centre the prior on. Measurements:
``docs/study-lincomb-pca.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core.errors import ConfigError
from core.metrics import objective_weights

#: Weight of the learned covariance against the isotropic prior (0 is the i.i.d. prior; chosen in
#: ``docs/study-lincomb-pca.md``).
PRIOR_MIX = 0.99
#: Relative ridges :func:`select_ridge` chooses from (see
#: ``core.reconstruction.lincomb_fit.fit_tables``).
RIDGE_GRID = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 3e-2)
#: Relative ridge of each leave-one-material-out fit of :func:`prior_factor`.
LOO_FIT_RIDGE = 1e-7

_GRAM: dict[tuple[str, bool, str], tuple[np.ndarray, np.ndarray]] = {}


def atoms(block: np.ndarray, *, squares: bool) -> np.ndarray:
    """The model's atoms from corpus tables: the tables (3M, k), or the tables and their squares
    stacked (6M, k) — atom ``3M + t`` is table t squared, in sr⁻²."""
    return np.concatenate([block, block * block]) if squares else block


def table_gram(
    corpus: Any, *, squares: bool = False, objective: str = "relative", chunk: int = 1 << 16
) -> tuple[np.ndarray, np.ndarray]:
    """Gram matrix of the model's atoms (:func:`atoms`) over the valid bins, and their norms.

    With ``objective="cosine"`` every bin's atom values are multiplied by cos θi·cos θo first
    (``core.metrics.objective_weights``): the Gram matrix of the space that objective measures.
    One chunked float64 pass over the corpus (tens of seconds at MERL size), kept in memory
    per corpus identity, ``squares`` and ``objective``.

    Returns
    -------
    gram : ndarray of float64, shape (q, q), q = 3·M (6·M with ``squares``)
        Column ``3·m + c`` is material m's channel c.
    norms : ndarray of float64, shape (q,)
        ‖Aₜ‖ over the valid bins (1 where an atom is black).
    """
    key = (corpus.identity, bool(squares), objective)
    if key in _GRAM:
        return _GRAM[key]
    weight = objective_weights(corpus.grid, objective)
    flat = corpus.values.reshape(3 * len(corpus), -1)
    q = flat.shape[0] * (2 if squares else 1)
    gram = np.zeros((q, q))
    for s in range(0, flat.shape[1], chunk):
        # float64: the leave-one-out solves of prior_factor amplify a float32 Gram's round-off.
        w = weight[s : s + chunk]
        block = np.array(flat[:, s : s + chunk], dtype=np.float64)
        block[:, w == 0] = 0.0  # invalid bins may hold anything
        block = atoms(block, squares=squares) * w
        gram += block @ block.T
    norms = np.sqrt(np.diag(gram))
    norms = np.where(norms > 0, norms, 1.0)
    if any(k[0] != corpus.identity for k in _GRAM):
        _GRAM.clear()  # one corpus at a time
    _GRAM[key] = (gram, norms)
    return gram, norms


def loo_coefficients(gram: np.ndarray, *, n_tables: int | None = None) -> np.ndarray:
    """Each unit-norm table as a least-squares combination of the other materials' atoms.

    Parameters
    ----------
    gram : ndarray, shape (q, q)
        :func:`table_gram`'s Gram matrix.
    n_tables : int or None, keyword-only
        3·M, the plain tables among the q atoms (the rest are their squares, atom
        ``n_tables + t`` of table t); None: every atom is a table.

    Returns
    -------
    ndarray of float64, shape (n_tables, q)
        Row t: coefficients of the unit-norm atoms that best reproduce unit table t over every
        valid bin, zero on the atoms of t's own material (ridge :data:`LOO_FIT_RIDGE` relative
        to the mean diagonal).
    """
    norms = np.sqrt(np.diag(gram))
    norms = np.where(norms > 0, norms, 1.0)
    G = gram / np.outer(norms, norms)
    q = G.shape[0]
    p = q if n_tables is None else int(n_tables)
    material = np.arange(q) % p // 3
    W = np.zeros((p, q))
    for m in range(p // 3):
        own = np.arange(3 * m, 3 * m + 3)
        rest = np.flatnonzero(material != m)
        Gs = G[np.ix_(rest, rest)]
        lam = LOO_FIT_RIDGE * np.trace(Gs) / rest.size
        W[np.ix_(own, rest)] = np.linalg.solve(Gs + lam * np.eye(rest.size), G[rest][:, own]).T
    return W


def prior_factor(
    corpus: Any, *, mix: float = PRIOR_MIX, squares: bool = False, objective: str = "relative"
) -> np.ndarray:
    """F with F Fᵀ the prior covariance of a new channel's unit-atom coefficients.

    Σ = mix · WᵀW/(3M) + (1 − mix) · tr(WᵀW/(3M))/q · I, W the leave-one-material-out
    coefficients (:func:`loo_coefficients`). Only its shape matters: the fit's ridge sets the
    scale.

    Parameters
    ----------
    corpus : Corpus
    mix : float in [0, 1], keyword-only
        0 gives the isotropic (i.i.d.) prior, F = I up to scale.
    squares : bool, keyword-only
        Atoms are the tables and their squares (:func:`atoms`).
    objective : {"relative", "cosine"}, keyword-only
        The space the leave-one-out fits are made in (:func:`table_gram`).

    Returns
    -------
    ndarray of float64, shape (q, q), q = 3·M (6·M with ``squares``)
    """
    if not 0.0 <= mix <= 1.0:
        raise ConfigError(f"prior mix must lie in [0, 1], got {mix}")
    W = loo_coefficients(
        table_gram(corpus, squares=squares, objective=objective)[0],
        n_tables=3 * len(corpus) if squares else None,
    )
    q = W.shape[1]
    S = W.T @ W / W.shape[0]
    S = mix * S + (1.0 - mix) * np.trace(S) / q * np.eye(q)
    ev, V = np.linalg.eigh(S)
    return V * np.sqrt(np.maximum(ev, 0.0))


def ridge_scale(X: np.ndarray) -> float:
    """Σ‖X‖²_F / (3q) for rows X (n, q): the absolute ridge is the relative one times this."""
    return float(np.sum(np.square(X))) / (3 * X.shape[1])


def _kernel(X: np.ndarray, channels: np.ndarray, rho: float) -> np.ndarray:
    """(X Xᵀ) ∘ C[oᵢ, oⱼ] with C = ρ·11ᵀ + (1 − ρ)·I."""
    same = channels[:, None] == channels[None, :]
    return (X @ X.T) * np.where(same, 1.0, rho)


def kernel_eig(
    X: np.ndarray, channels: np.ndarray, *, channel_correlation: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (n,) and eigenvectors (n, n) of the kernel (X Xᵀ) ∘ C[oᵢ, oⱼ] of rows X.

    One decomposition serves :func:`select_ridge` and :func:`nearest_material` (pass it as
    their ``eig``); it is the O(n³) part of both.
    """
    return np.linalg.eigh(
        _kernel(np.asarray(X, dtype=np.float64), np.asarray(channels), channel_correlation)
    )


def _loo(ev: np.ndarray, V: np.ndarray, b: np.ndarray, lam: float) -> np.ndarray:
    """Leave-one-out residuals αᵢ / [(K + λI)⁻¹]ᵢᵢ from K = V diag(ev) Vᵀ."""
    inv = 1.0 / (np.maximum(ev, 0.0) + lam)
    return (V @ (inv * (V.T @ b))) / ((V**2) @ inv)


def loo_residuals(
    X: np.ndarray, b: np.ndarray, channels: np.ndarray, lam: float, *, channel_correlation: float
) -> np.ndarray:
    """Leave-one-out residuals of the MAP fit, in closed form.

    For the kernel fit α = (K + λI)⁻¹ b (``core.reconstruction.lincomb_fit.fit_tables``'s dual), the
    residual of row i predicted from the other rows is αᵢ / [(K + λI)⁻¹]ᵢᵢ.

    Parameters
    ----------
    X : ndarray, shape (n, q)
        Rows in the prior's whitened coordinates (unit tables times the prior factor).
    b : ndarray, shape (n,)
    channels : ndarray of int, shape (n,)
    lam : float
        Absolute ridge λ > 0.
    channel_correlation : float, keyword-only

    Returns
    -------
    ndarray of float64, shape (n,)
    """
    ev, V = kernel_eig(X, channels, channel_correlation=channel_correlation)
    return _loo(ev, V, np.asarray(b, dtype=np.float64), lam)


def select_ridge(
    X: np.ndarray,
    b: np.ndarray,
    channels: np.ndarray,
    *,
    channel_correlation: float,
    grid: tuple[float, ...] = RIDGE_GRID,
    eig: tuple[np.ndarray, np.ndarray] | None = None,
) -> float:
    """The relative ridge of ``grid`` with the least leave-one-out squared error.

    λ = ridge · Σ‖X‖²_F / (3q), as in ``core.reconstruction.lincomb_fit.fit_tables``. One
    eigendecomposition of the n × n kernel serves every candidate (:func:`loo_residuals`'
    formula).

    Parameters
    ----------
    X, b, channels : see :func:`loo_residuals`
    channel_correlation : float, keyword-only
    grid : tuple of float, keyword-only
        Candidate relative ridges (> 0).
    eig : (eigenvalues, eigenvectors) or None, keyword-only
        :func:`kernel_eig` of the same rows, if already computed.

    Returns
    -------
    float, one of ``grid``.
    """
    X = np.asarray(X, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ev, V = kernel_eig(X, channels, channel_correlation=channel_correlation) if eig is None else eig
    scale = ridge_scale(X)
    scores = [float(np.sum(_loo(ev, V, b, r * scale) ** 2)) for r in grid]
    return float(grid[int(np.argmin(scores))])


def nearest_material(
    X: np.ndarray,
    own: np.ndarray,
    b: np.ndarray,
    channels: np.ndarray,
    lam: float,
    *,
    channel_correlation: float,
    eig: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[int, float]:
    """The corpus material that, scaled, best explains the rows as the prior's mean.

    The prior of the tables fit is centred on 0: a new material is a combination of every
    table. With few rows it does better centred on one corpus material m, scaled by s: the
    rows b = s·tₘ + r, tₘ[i] material m's own table of row i's channel at row i's bin, and
    the rest r the zero-mean prior's. For each m, s is the generalised-least-squares scale
    under the rows' covariance K + λI (K the kernel of X, :func:`loo_residuals`), and the
    m with the least rᵀ(K + λI)⁻¹r among those with s > 0 — the most probable if the new
    material is one of the corpus materials plus what the prior allows — is chosen.

    Parameters
    ----------
    X : ndarray, shape (n, q)
        Rows in the prior's whitened coordinates.
    own : ndarray, shape (n, M)
        tₘ for every material (with the rows' weights), 1/sr.
    b : ndarray, shape (n,)
        Measured values (with the same weights), 1/sr.
    channels : ndarray of int, shape (n,)
    lam : float
        Absolute ridge λ > 0 (relative ridge × :func:`ridge_scale`).
    channel_correlation : float, keyword-only
    eig : (eigenvalues, eigenvectors) or None, keyword-only
        :func:`kernel_eig` of X, if already computed.

    Returns
    -------
    m : int
        Index of the material, or -1 if no tₘ explains the rows with a positive scale.
    s : float
        Its scale, > 0 (0.0 when m is -1).
    """
    b = np.asarray(b, dtype=np.float64)
    own = np.asarray(own, dtype=np.float64)
    ev, V = kernel_eig(X, channels, channel_correlation=channel_correlation) if eig is None else eig
    Km = V @ ((V.T @ own) / (np.maximum(ev, 0.0) + lam)[:, None])  # (K + λI)⁻¹ tₘ
    norm2 = np.einsum("ik,ik->k", own, Km)
    s = np.where(norm2 > 0, Km.T @ b, 0.0) / np.where(norm2 > 0, norm2, 1.0)
    # A BRDF is a positive multiple of a material, never a negative one.
    ok = (norm2 > 0) & (s > 0)
    if not ok.any():
        return -1, 0.0
    # rᵀ(K+λI)⁻¹r = bᵀ(K+λI)⁻¹b − s²·tₘᵀ(K+λI)⁻¹tₘ at the GLS scale; the first term is common.
    gain = np.where(ok, s**2 * norm2, -np.inf)
    m = int(np.argmax(gain))
    return m, float(s[m])
