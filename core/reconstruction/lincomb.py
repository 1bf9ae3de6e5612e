"""A new BRDF as a linear combination of corpus BRDFs (Matusik et al. 2003, section 7).

Rows are constraints — one (bin, channel) each, numbered ``row = channel · grid.size + bin``.
A plan picks ``n`` rows; the coefficients are fitted to the ``n`` measured values and the
estimate is the combination over the whole table. Three models (:data:`MODELS`, recorded in the
plan's ``meta["model"]``, which ``evaluate`` and ``reconstruct`` follow):

- ``"materials"`` (the paper's): one coefficient per corpus material, shared by R, G, B;
  f_o = Σₘ cₘ Pₘ,ₒ, fitted by the pseudo-inverse (ridge optional). Bounded at 4.0 % median
  relative RMS on the four held-out MERL materials even when fitted to every row.
- ``"tables"`` (the default): every output channel is its own combination of all 3·M (material,
  channel) tables Aₜ, f_o = Σₜ W_o,ₜ Aₜ, so a measured colour need not be a corpus colour (bound 1.4
  %). Each sample constrains one channel's 3·M unknowns only, so the fit is a MAP solve under a
  Gaussian prior (:func:`fit_tables`): the unit-norm tables' coefficients are i.i.d. — the prior
  whose covariance is the corpus's own spread of tables, the linear analogue of
  ``core.reconstruction.pca``'s — and the three channels' coefficients correlated (ρ = 0.999), so a
  red sample informs green and blue: 2.54 % median from 800 samples. Plans now learn the prior's
  covariance from the corpus and the fit chooses its ridge by leave-one-out
  (``core.reconstruction.tables_prior``): 2.23 %.
- ``"tables-squared"``: the same with 6·M atoms, the tables and their squares
  (``core.reconstruction.tables_prior.atoms``). Squares sharpen and deepen the lobes a combination
  can make: the bound falls from 1.43 to 0.88 %, and from 800 samples the median is 2.0 %. Below
  ~400 samples the extra unknowns cost more than they give (7.1 vs 6.3 % at 100).

With few rows the tables models centre their prior on the corpus material that, scaled, best
explains the rows (``trend="material"``, :func:`lincomb_method`;
``core.reconstruction.tables_prior.nearest_material``) and fit only the rest: 6.7 → 6.0 % at 100
samples (mean over ten plans), no change at 800.

A plan minimises one error (``objective``, ``core.metrics.OBJECTIVES``): the relative RMS of f,
the paper's, or that of f·cos θi·cos θo. On MERL tables 79–93 % of ‖f‖² lies at θh < 4.4°,
θd ≥ 80°, where little light is reflected (``benchmarks/study_energy.py``); a ``cosine`` plan
spends its rows on the light instead, and from 800 samples reaches a cosine-weighted error of
2.0 % against 10 % for a ``relative`` plan (whose relative RMS it trades: 8.1 vs 2.2 %).

Rows are drawn with probability p = ``mix`` · score + (1 − ``mix``) · uniform, systematically along
the table (``core.reconstruction.sampling``), and each equation is weighted by 1/√π (π its inclusion
probability), which makes the fit a sketch of the full least-squares problem. The score
(:data:`SAMPLINGS`) is the *ridge leverage* of the bin in the unit-norm tables, ℓ_b = a_bᵀ (Ĝ +
λI)⁻¹ a_b (:func:`bin_leverage`), the statistically right sketch for least squares (the default), or
the row's corpus *energy* Σₘ Pₘ[row]² (the first version). Leverage took the paper's model from 5.6
to 4.2 % at 800 samples.

Greedy swaps that lower the condition number of XᵀX (:func:`select_rows`) remain available for the
materials model. Row scaling matters there (docs/reference-facts.md): on raw values the criterion
chases the specular peak; :data:`SCALINGS` are the ways rows can be scaled before conditioning is
judged, ``"unit"`` measured best. They did not lower the held-out error
(``docs/study-lincomb-pca.md``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from core.brdf import TabulatedBrdf
from core.compiled import kernel
from core.errors import ConfigError, check_choice
from core.metrics import OBJECTIVES, cosine_weights, objective_weights
from core.plans import ALL_CHANNELS, Plan, corpus_folder
from core.reconstruction.reconstruct import method
from core.reconstruction.sampling import DRAWS, inclusion_probabilities, systematic_sample
from core.reconstruction.tables_prior import (
    PRIOR_MIX,
    atoms,
    kernel_eig,
    nearest_material,
    prior_factor,
    ridge_scale,
    select_ridge,
    table_gram,
)

#: Row scalings for judging conditioning: name → normalise rows to unit norm afterwards.
SCALINGS = {"raw": False, "unit": True, "cosine": False, "log": True}
#: Row weightings of the fit: ``plan`` (the plan's ``data["weights"]``, else none), ``none``
#: (the paper's pseudo-inverse on raw values), ``unit`` (1/‖row‖ across the corpus).
WEIGHTINGS = ("plan", "none", "unit")
#: Most rows a plan-less fit gathers from a measured table (drawn at random beyond that).
MAX_FIT_ROWS = 200_000
#: Linear models of a new BRDF (see the module notes).
MODELS = ("materials", "tables", "tables-squared")
#: The models whose unknowns are per-channel atom coefficients (:func:`fit_tables`); with
#: ``tables-squared`` the atoms are the tables and their squares.
TABLE_MODELS = ("tables", "tables-squared")
#: Row scores of the plan's random draw: ridge leverage of the bin, or corpus energy of the row.
SAMPLINGS = ("leverage", "energy")
#: λ of the leverage scores, relative to the unit-norm tables' Gram diagonal (measured: 1e-3
#: and 1e-2 gave 3.4 / 3.2 % at 800 samples; 1e-2 is the default).
LEVERAGE_RIDGE = 1e-2
#: Default relative ridge of the tables fit, and the prior correlation of the three channels'
#: coefficients: chosen by leave-one-out over corpus materials (``docs/study-lincomb-pca.md``).
TABLES_RIDGE = 1e-5
CHANNEL_CORRELATION = 0.999
#: Priors of the tables model's coefficients: learned from the corpus
# (``core.reconstruction.tables_prior``),
#: or i.i.d. (the first version).
PRIORS = ("corpus", "iid")
#: A plan's ``ridge`` that chooses it per fit by leave-one-out
# (``core.reconstruction.tables_prior``).
LOO = "loo"
#: Means of the tables model's prior: 0, or the corpus material that best explains the rows
#: (``core.reconstruction.tables_prior.nearest_material``; 6.7 → 6.0 % at 100 samples, the same at
# 800).
TRENDS = ("none", "material")
#: Candidate pool drawn before greedy swaps (``swaps > 0``).
SWAP_POOL = 200_000

_LEVERAGE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

#: Called as ``(attempt, swaps, condition)`` after each exchange attempt of a plan build.
SwapProgress = Callable[[int, int, float], None]


def _unit_rows(rows: np.ndarray) -> np.ndarray:
    """Rows (..., m) scaled to unit norm along the last axis; zero rows stay zero."""
    norms = np.linalg.norm(rows, axis=-1, keepdims=True)
    return rows / np.where(norms > 0, norms, 1.0)


def condition(rows: np.ndarray) -> float:
    """Ratio of largest to smallest eigenvalue of XᵀX for rows X (n, m) or groups (n, g, m)."""
    X = np.asarray(rows, dtype=np.float64)
    X = X.reshape(-1, X.shape[-1])
    return _cond_of_gram(X.T @ X)


def _cond_of_gram(G: np.ndarray) -> float | np.ndarray:
    """Condition number of one Gram matrix (m, m) or of a stack (k, m, m)."""
    ev = np.linalg.eigvalsh(G)
    lo, hi = ev[..., 0], ev[..., -1]
    out = np.where(lo > 1e-300 * np.maximum(hi, 1.0), hi / np.where(lo > 0, lo, 1.0), np.inf)
    return float(out) if out.ndim == 0 else out


def select_rows(
    P: np.ndarray,
    n: int,
    *,
    swaps: int = 2000,
    candidates: int = 64,
    screen: int = 0,
    normalise: bool = True,
    rng: np.random.Generator,
    progress: SwapProgress | None = None,
) -> np.ndarray:
    """Choose ``n`` well-conditioned rows (or row groups) of a matrix by greedy swaps.

    Starts from ``n`` random rows; each swap attempt takes one row inside at random,
    tries rows outside in its place and keeps the best if it lowers cond(XᵀX).

    Parameters
    ----------
    P : ndarray, shape (n_rows, m) or (n_rows, g, m)
        One row per constraint, or a group of ``g`` rows measured together (a bin's three
        channels); the Gram matrix of a selection is Σ Pᵢᵀ Pᵢ over its members.
    n : int
        Number of rows (groups) to pick; ``n·g ≥ m`` (paper: 800 rows, m = materials).
    swaps : int, keyword-only
        Swap attempts.
    candidates : int, keyword-only
        Rows outside tried per attempt (their condition numbers in one batched call).
    screen : int, keyword-only
        If > ``candidates``: draw this many rows outside and try the ``candidates`` of them
        with the most energy along the current weakest eigenvector (the direction a swap
        must strengthen). 0 tries ``candidates`` random rows, as the paper does.
    normalise : bool, keyword-only
        Scale each row to unit norm first, so magnitude does not decide (see the module notes).
    rng : numpy Generator, keyword-only
    progress : callable(done, total, condition), keyword-only

    Returns
    -------
    ndarray of int64, shape (n,), row indices into P (sorted).

    Raises
    ------
    ValueError
        Fewer rows than unknowns, or more rows asked for than P holds.
    """
    U = np.asarray(P, dtype=np.float64)
    if U.ndim == 2:
        U = U[:, None, :]
    n_rows, g, m = U.shape
    if n * g < m:
        raise ValueError(f"need at least as many rows ({n * g}) as unknowns ({m})")
    if n > n_rows:
        raise ValueError(f"asked for {n} rows of a matrix with {n_rows}")
    if normalise:
        U = _unit_rows(U)
    chosen = rng.choice(n_rows, size=n, replace=False)
    inside = np.zeros(n_rows, dtype=bool)
    inside[chosen] = True
    flat = U[chosen].reshape(-1, m)
    G = flat.T @ flat
    best = _cond_of_gram(G)
    for attempt in range(1, swaps + 1):
        pos = int(rng.integers(n))
        pool = rng.integers(n_rows, size=max(screen, candidates))
        pool = np.unique(pool[~inside[pool]])
        if pool.size > candidates:
            weakest = np.linalg.eigh(G)[1][:, 0]
            energy = np.sum((U[pool] @ weakest) ** 2, axis=1)
            pool = pool[np.argpartition(energy, -candidates)[-candidates:]]
        out_block = U[chosen[pos]]
        base = G - out_block.T @ out_block
        if pool.size:
            trials = base + np.einsum("kgi,kgj->kij", U[pool], U[pool])
            conds = _cond_of_gram(trials)
            k = int(np.argmin(conds))
            if conds[k] < best:
                inside[chosen[pos]] = False
                inside[pool[k]] = True
                chosen[pos] = pool[k]
                G, best = trials[k], float(conds[k])
        if progress is not None:
            progress(attempt, swaps, best)
    return np.sort(chosen).astype(np.int64)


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


# -- rows of a table, a plan and a corpus ----------------------------------------------------------


def plan_rows(plan: Plan) -> np.ndarray:
    """The plan's (bin, channel) constraints as rows ``channel · grid.size + bin``.

    Returns
    -------
    ndarray of int64, shape (plan.n_samples,), sorted, unique.
    """
    every = plan.channels == ALL_CHANNELS
    size = plan.grid.size
    rows = [plan.bins[~every] + size * plan.channels[~every].astype(np.int64)]
    rows += [plan.bins[every] + size * c for c in range(3)]
    return np.unique(np.concatenate(rows))


def rows_to_plan_arrays(rows: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``channel · size + bin`` → (bins int64, channels int8) for a :class:`Plan`."""
    rows = np.asarray(rows, dtype=np.int64)
    return rows % size, (rows // size).astype(np.int8)


def valid_rows(grid: Any) -> np.ndarray:
    """Every row (bin, channel) at a physically valid bin, shape (3·n_valid,), int64."""
    valid = np.flatnonzero(grid.valid.ravel())
    return np.concatenate([valid + c * grid.size for c in range(3)])


def corpus_rows(corpus: Any, rows: np.ndarray) -> np.ndarray:
    """Corpus values at rows: float64 array (len(rows), n_materials), in 1/sr."""
    flat = corpus.values.reshape(len(corpus), -1)
    order = np.argsort(rows)
    out = np.empty((len(rows), len(corpus)), dtype=np.float64)
    out[order] = flat[:, np.asarray(rows)[order]].T  # sorted reads of the memory map
    return out


def scale_rows(X: np.ndarray, rows: np.ndarray, grid: Any, scaling: str) -> np.ndarray:
    """Corpus rows (k, m) in 1/sr as judged for conditioning (see :data:`SCALINGS`).

    ``raw`` and ``unit``: f (``unit`` is normalised by :func:`select_rows`);
    ``cosine``: f·cosθi·cosθo; ``log``: ln(1 + f·cosθi·cosθo), then normalised.
    """
    check_choice("scaling", scaling, SCALINGS)
    if scaling in ("raw", "unit"):
        return X
    w = cosine_weights(grid).ravel()[np.asarray(rows) % grid.size][:, None]
    return X * w if scaling == "cosine" else np.log1p(np.clip(X, 0.0, None) * w)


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


def row_energy(corpus: Any, *, chunk: int = 1 << 18) -> np.ndarray:
    """Σₘ Pₘ[row]² for every row ``channel · size + bin``: shape (3·grid.size,), float64, sr⁻²."""
    flat = corpus.values.reshape(len(corpus), -1)
    out = np.empty(flat.shape[1])
    for s in range(0, flat.shape[1], chunk):
        block = flat[:, s : s + chunk]
        out[s : s + chunk] = np.einsum("ij,ij->j", block, block)
    return out


# -- the tables model ------------------------------------------------------------------------------


def table_rows(corpus: Any, bins: np.ndarray, *, squares: bool = False) -> np.ndarray:
    """Every corpus table (and with ``squares`` its square) at the given bins.

    Column ``3·m + c`` is material m's channel c, the order of ``corpus.values``; with
    ``squares`` column ``3M + t`` is table t squared (``core.reconstruction.tables_prior.atoms``).

    Returns
    -------
    ndarray of float64, shape (len(bins), 3·M) or (len(bins), 6·M); 1/sr (squares sr⁻²).
    """
    bins = np.asarray(bins, dtype=np.int64)
    flat = corpus.values.reshape(3 * len(corpus), -1)
    order = np.argsort(bins)
    out = np.empty((bins.size, flat.shape[0]), dtype=np.float64)
    out[order] = flat[:, bins[order]].T  # sorted reads of the memory map
    return atoms(out.T, squares=squares).T


def bin_leverage(
    corpus: Any, *, ridge: float = LEVERAGE_RIDGE, objective: str = "relative", chunk: int = 1 << 16
) -> tuple[np.ndarray, np.ndarray]:
    """Ridge leverage of every bin in the corpus tables, and the tables' norms.

    With Aₜ the 3·M tables scaled to unit norm over the valid bins and Ĝ their Gram matrix, ℓ_b =
    a_bᵀ (Ĝ + ridge·I)⁻¹ a_b, a_b the scaled tables at bin b. Σ_b ℓ_b is the effective number of
    table coefficients at that ridge. Two chunked passes over the corpus (the Gram matrix of
    ``core.reconstruction.tables_prior.table_gram``, then the scores in float32; tens of seconds at
    MERL size); the result is kept in memory per (corpus identity, ridge, objective). With
    ``objective="cosine"`` the tables are those of f·cos θi·cos θo
    (``core.metrics.objective_weights``), the space that objective's error is measured in.

    Parameters
    ----------
    corpus : Corpus
    ridge : float, keyword-only
        λ relative to Ĝ's unit diagonal (> 0).
    objective : {"relative", "cosine"}, keyword-only
        The weighting of the bins (``core.metrics.OBJECTIVES``).
    chunk : int, keyword-only
        Bins per step (float32 temporaries ≈ 3·M · chunk · 4 bytes).

    Returns
    -------
    leverage : ndarray of float64, shape (grid.size,)
        Dimensionless, 0 at invalid bins.
    norms : ndarray of float64, shape (3·n_materials,)
        ‖Aₜ‖ over the valid bins, 1/sr (1 where a table is black).
    """
    if not ridge > 0:
        raise ConfigError(f"leverage ridge must be > 0, got {ridge}")
    key = (corpus.identity, float(ridge), objective)
    if key in _LEVERAGE:
        return _LEVERAGE[key]
    size = corpus.grid.size
    weight = objective_weights(corpus.grid, objective)
    flat = corpus.values.reshape(3 * len(corpus), -1)
    gram, norms = table_gram(corpus, objective=objective, chunk=chunk)
    ev, vec = np.linalg.eigh(gram / np.outer(norms, norms))
    # ‖L a‖² = aᵀ (Ĝ + λ)⁻¹ a for the unscaled a: L = diag(1/√(ev + λ)) Vᵀ diag(1/norms).
    L = ((vec / np.sqrt(np.maximum(ev, 0.0) + ridge)).T / norms[None, :]).astype(np.float32)
    lev = np.zeros(size)
    for s in range(0, size, chunk):
        w = weight[s : s + chunk]
        block = np.array(flat[:, s : s + chunk], dtype=np.float32)
        block[:, w == 0] = 0.0
        y = L @ (block * w.astype(np.float32))
        lev[s : s + block.shape[1]] = np.einsum("ij,ij->j", y, y)
    if any(k[0] != corpus.identity for k in _LEVERAGE):
        _LEVERAGE.clear()  # one corpus at a time
    _LEVERAGE[key] = (lev, norms)
    return lev, norms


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
        Table norms (:func:`bin_leverage`); the prior is on W·norms.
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


# -- plan and method -------------------------------------------------------------------------------


def row_probabilities(
    corpus: Any, *, mix: float, objective: str = "relative"
) -> tuple[np.ndarray, np.ndarray]:
    """The valid rows and an energy-based sampling distribution over them.

    ``p = mix · energy/Σ energy + (1 − mix) · uniform``, energy = Σₘ Pₘ[row]²
    (:func:`row_energy`), times c² with the ``objective``'s weight c of the row's bin
    (``core.metrics.objective_weights``). Drawing rows ∝ energy and weighting each equation
    by 1/√p makes the fit a sketch of the full least-squares problem (the peak rows, which
    hold most of a BRDF's energy, are drawn as often as they matter); the uniform part keeps
    every region of the table represented.

    Returns
    -------
    rows : ndarray of int64, shape (3·n_valid,)
    p : ndarray of float64, same shape, sums to 1
    """
    rows = valid_rows(corpus.grid)
    c = objective_weights(corpus.grid, objective)[rows % corpus.grid.size]
    return rows, _mixed(row_energy(corpus)[rows] * c**2, mix)


def leverage_probabilities(
    corpus: Any, *, mix: float, ridge: float = LEVERAGE_RIDGE, objective: str = "relative"
) -> tuple[np.ndarray, np.ndarray]:
    """The valid rows and a leverage-based sampling distribution over them.

    ``p = mix · ℓ/Σ ℓ + (1 − mix) · uniform`` with ℓ the bin's ridge leverage
    (:func:`bin_leverage`, in the ``objective``'s weighting), the same for the bin's three
    channels.

    Returns
    -------
    rows : ndarray of int64, shape (3·n_valid,)
    p : ndarray of float64, same shape, sums to 1
    """
    rows = valid_rows(corpus.grid)
    lev = bin_leverage(corpus, ridge=ridge, objective=objective)[0]
    return rows, _mixed(lev[rows % corpus.grid.size], mix)


def _mixed(score: np.ndarray, mix: float) -> np.ndarray:
    """``mix · score/Σ score + (1 − mix) · uniform``, normalised to sum to 1."""
    if not 0.0 <= mix <= 1.0:
        raise ValueError(f"mix must lie in [0, 1], got {mix}")
    p = (1.0 - mix) / score.size + mix * score / score.sum()
    return p / p.sum()


def check_plan_size(corpus: Any, n: int, *, model: str, prior: str = "corpus") -> None:
    """Raise ConfigError unless a plan of ``n`` rows of ``model`` can be drawn from ``corpus``:
    1 to 3 × the grid's valid bins, at least one row per material for the materials model, and
    two materials or more for a learned prior (each is fitted from the others)."""
    rows_there = 3 * int(np.count_nonzero(corpus.grid.valid))
    if not 0 < n <= rows_there:
        raise ConfigError(
            f"a lincomb plan needs 1 to {rows_there:,} rows (3 channels × the grid's valid "
            f"bins), not {n:,}"
        )
    if model == "materials" and n < len(corpus):
        raise ConfigError(
            f"the materials model needs at least one row per corpus material ({len(corpus)}), "
            f"not {n}"
        )
    if model in TABLE_MODELS and prior == "corpus" and len(corpus) < 2:
        raise ConfigError(
            "the learned prior fits each corpus material from the others: it needs 2 materials "
            f"or more, this corpus has {len(corpus)}"
        )


def build_plan(
    corpus: Any,
    n: int = 800,
    *,
    model: str = "tables",
    objective: str = "relative",
    sampling: str = "leverage",
    scaling: str = "unit",
    mix: float | None = None,
    leverage_ridge: float = LEVERAGE_RIDGE,
    draw: str = "systematic",
    prior: str = "corpus",
    prior_mix: float = PRIOR_MIX,
    trend: str = "material",
    ridge: float | str | None = None,
    channel_correlation: float = CHANNEL_CORRELATION,
    swaps: int = 0,
    candidates: int = 64,
    screen: int = 1024,
    pool: int | None = None,
    reach: np.ndarray | None = None,
    rng: np.random.Generator,
    progress: SwapProgress | None = None,
    name: str = "lincomb-800",
) -> Plan:
    """A plan of ``n`` (bin, channel) constraints for the linear-combination method.

    Rows are drawn without replacement with probability p (``sampling``, ``mix``), each with
    inclusion probability π ≈ n·p, and get the fit weight 1/√(π·N/n) (mean 1). With
    ``swaps > 0`` (materials model only) a candidate pool is drawn instead, the weighted rows
    are scaled (``scaling``) and ``n`` of them chosen by greedy swaps (:func:`select_rows`).

    Parameters
    ----------
    corpus : Corpus
    n : int
        Scalar measurements (paper: 800); at least ``len(corpus)`` for the materials model.
    model : {"tables", "tables-squared", "materials"}, keyword-only
        Recorded in the plan; the reconstruction fits it (see the module notes).
    objective : {"relative", "cosine"}, keyword-only
        The error the plan is made to minimise (``core.metrics.OBJECTIVES``): the relative RMS
        of f (the paper's), or of f·cos θi·cos θo, which counts errors by the light they
        reflect rather than at the grazing bins where MERL tables hold most of ‖f‖². With
        ``cosine`` the draw's scores, the prior and the table norms are computed on the
        cosine-weighted tables, rows at bins whose weight is 0 are never drawn, and every fit
        weight carries its bin's cos θi·cos θo, so the reconstruction needs nothing else
        (with :func:`lincomb_method`'s default ``weighting="plan"``). The swap ``scaling``
        sees these weighted rows: ``"cosine"`` would weigh them twice.
    sampling : {"leverage", "energy"}, keyword-only
        Score of the draw: the bin's ridge leverage (:func:`leverage_probabilities`) or the
        row's corpus energy (:func:`row_probabilities`).
    scaling : str, keyword-only
        A key of :data:`SCALINGS`, applied to the weighted rows for the swap criterion.
    mix : float, keyword-only
        Score share of the sampling distribution: 0 uniform over valid rows, 1 ∝ score.
        None: 0.9 for ``leverage``, 0.5 for ``energy`` (the values measured best).
    leverage_ridge : float, keyword-only
        λ of the leverage scores.
    draw : {"systematic", "random"}, keyword-only
        ``systematic`` spreads the draw over the table in bin-major order
        (:func:`core.reconstruction.sampling.systematic_sample`); ``random`` is ``rng.choice`` with
        p (the first version).
    prior : {"corpus", "iid"}, keyword-only
        Tables model: the coefficients' prior, learned from the corpus
        (:func:`core.reconstruction.tables_prior.prior_factor`, stored in ``data["prior_factor"]``)
        or i.i.d.
    prior_mix : float, keyword-only
        Weight of the learned covariance (``prior="corpus"``).
    trend : {"material", "none"}, keyword-only
        Tables models: the prior's mean the reconstruction uses by default (recorded in
        ``meta``; see :func:`lincomb_method`).
    ridge : float, "loo" or None, keyword-only
        Relative ridge the reconstruction uses by default (recorded in ``meta``); ``"loo"`` chooses
        it per fit by leave-one-out (:func:`core.reconstruction.tables_prior.select_ridge`). None:
        ``"loo"`` for the tables model, 0 (pseudo-inverse) for the materials model.
    channel_correlation : float, keyword-only
        Prior correlation of the channels' table coefficients the tables fit uses by default
        (recorded in ``meta``; see :func:`fit_tables`).
    swaps, candidates, screen : int, keyword-only
        Passed to :func:`select_rows`; ``swaps=0`` (the default) keeps the random draw:
        on the MERL corpus 1,000 swaps cut cond(XᵀX) of the unit rows 30-fold but did not
        lower the held-out error, and took minutes (``docs/study-lincomb-pca.md``).
    pool : int or None, keyword-only
        Candidate rows drawn before choosing ``n`` of them at random or by swaps; None draws
        the ``n`` rows directly (no swaps) or :data:`SWAP_POOL` candidates (swaps).
    reach : ndarray of bool, shape ``corpus.grid.shape``, or None, keyword-only
        Bins a rig measures (``core.acquisition.arm_angles.reach``): rows are drawn there only, and
        the fit still reconstructs the whole table. ``meta["reach_bins"]`` counts them.
    rng : numpy Generator, keyword-only
    progress : callable(done, total, condition), keyword-only
    name : str, keyword-only

    Returns
    -------
    Plan
        method ``"lincomb"``, one channel per row, ``data["weights"]`` (n,) the fit weight of
        each row in plan order (sorted rows ``channel · size + bin``) and, for the table
        models, ``data["table_norms"]`` (q,) and with ``prior="corpus"``
        ``data["prior_factor"]`` (q, q), q = 3·M atoms (6·M for ``tables-squared``); ``meta``
        holds the corpus identity and names, n, model, the options (``draw``, ``prior``,
        ``prior_mix``, …), the fit's ``ridge`` (a number or ``"loo"``), and for the materials
        model the condition numbers of the scaled rows (``condition``) and of the weighted rows
        the fit solves (``condition_fit``), for the table models the effective number of
        coefficients per channel at the leverage ridge (``leverage_dof``).

    Raises
    ------
    ConfigError
        Unknown model, sampling, draw, prior or scaling; swaps asked for with the tables model;
        more rows than the grid holds, or fewer than the materials model's unknowns.
    """
    check_choice("model", model, MODELS)
    check_choice("draw", draw, DRAWS)
    check_choice("prior", prior, PRIORS)
    check_choice("sampling", sampling, SAMPLINGS)
    check_choice("scaling", scaling, SCALINGS)
    check_choice("objective", objective, OBJECTIVES)
    check_choice("trend", trend, TRENDS)
    if model in TABLE_MODELS and swaps:
        raise ConfigError("swaps apply to the materials model only")
    grid = corpus.grid
    check_plan_size(corpus, n, model=model, prior=prior)
    if mix is None:
        mix = 0.9 if sampling == "leverage" else 0.5
    if sampling == "leverage":
        every, p = leverage_probabilities(
            corpus, mix=mix, ridge=leverage_ridge, objective=objective
        )
    else:
        every, p = row_probabilities(corpus, mix=mix, objective=objective)
    # Rows never drawn: of weight 0 under the objective (they would be measured and then
    # ignored), and outside the rig's reach.
    c = objective_weights(grid, objective)
    usable = c[every % grid.size] > 0
    if reach is not None:
        reach = np.asarray(reach, dtype=bool)
        if reach.shape != grid.shape:
            raise ConfigError(f"the reach mask must be of shape {grid.shape}, not {reach.shape}")
        usable &= reach.ravel()[every % grid.size]
    if not usable.all():
        p = np.where(usable, p, 0.0)
        if n > (left := int(np.count_nonzero(p > 0))):
            where = "in the rig's reach" if reach is not None else f"of {objective} weight > 0"
            raise ConfigError(f"a lincomb plan of {n:,} rows: only {left:,} rows lie {where}")
        p = p / p.sum()
    if pool is None:
        pool = SWAP_POOL if swaps else n
    k = min(max(pool, n), int(np.count_nonzero(p > 0)))
    if draw == "random":
        pick = rng.choice(every.size, size=k, replace=False, p=p)
        pick = pick[np.argsort(every[pick])]
        weights = 1.0 / np.sqrt(p[pick] * every.size)
    else:
        pi = inclusion_probabilities(p, k)
        bin_major = np.lexsort((every // grid.size, every % grid.size))
        pick = systematic_sample(pi, order=bin_major, rng=rng)  # sorted, as ``every`` is
        weights = 1.0 / np.sqrt(pi[pick] * every.size / k)
    cand = every[pick]
    if ridge is None:
        ridge = LOO if model in TABLE_MODELS else 0.0
    meta: dict[str, Any] = {
        "corpus": corpus.identity,
        "corpus_identity": corpus.identity,  # the key CWB plans keep it under too
        "corpus_names": list(corpus.names),
        "n": int(n),
        "model": model,
        "objective": objective,
        "sampling": sampling,
        "mix": float(mix),
        "draw": draw,
        "ridge": _ridge_option(ridge),
    }
    if reach is not None:
        meta["reach_bins"] = int(np.count_nonzero(reach & grid.valid))
    if sampling == "leverage":
        meta["leverage_ridge"] = float(leverage_ridge)
    if model in TABLE_MODELS:
        squares = model == "tables-squared"
        meta["channel_correlation"] = float(channel_correlation)
        meta["prior"] = prior
        meta["trend"] = trend
        if cand.size > n:
            cand, weights = _subset(cand, weights, n, rng)
        lev = bin_leverage(corpus, ridge=leverage_ridge, objective=objective)[0]
        meta["leverage_dof"] = float(lev.sum())
        bins, channels = rows_to_plan_arrays(cand, grid.size)
        norms = table_gram(corpus, squares=squares, objective=objective)[1]
        data = {"weights": weights * c[cand % grid.size], "table_norms": norms}
        if prior == "corpus":
            meta["prior_mix"] = float(prior_mix)
            data["prior_factor"] = prior_factor(
                corpus, mix=prior_mix, squares=squares, objective=objective
            )
        return Plan(name, "lincomb", grid, bins, channels, data=data, meta=meta)
    weights = weights * c[cand % grid.size]
    X = corpus_rows(corpus, cand) * weights[:, None]
    keep = np.linalg.norm(X, axis=1) > 0
    if keep.sum() >= n:  # drop rows black in every material, unless the draw is the plan
        cand, weights, X = cand[keep], weights[keep], X[keep]
    S = scale_rows(X, cand, grid, scaling)
    picked = select_rows(
        S,
        n,
        swaps=swaps,
        candidates=candidates,
        screen=screen,
        normalise=SCALINGS[scaling],
        rng=rng,
        progress=progress,
    )
    bins, channels = rows_to_plan_arrays(cand[picked], grid.size)
    scaled = _unit_rows(S[picked]) if SCALINGS[scaling] else S[picked]
    meta.update(
        scaling=scaling,
        swaps=int(swaps),
        candidates=int(candidates),
        screen=int(screen),
        pool=int(cand.size),
        condition=condition(scaled),
        condition_fit=condition(X[picked]),
    )
    data = {"weights": weights[picked]}
    return Plan(name, "lincomb", grid, bins, channels, data=data, meta=meta)


def _ridge_option(ridge: float | str) -> float | str:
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


def _subset(
    rows: np.ndarray, weights: np.ndarray, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` of the sorted rows at random (with their weights), still sorted."""
    keep = np.sort(rng.choice(rows.size, size=n, replace=False))
    return rows[keep], weights[keep]


def _measured_rows(
    measured: TabulatedBrdf, plan: Plan | None, rng: np.random.Generator | None
) -> np.ndarray:
    """Rows to fit: every channel measured at the plan's bins, else every finite valid row
    (capped). A scan measures R, G and B wherever it measures: the channels the plan did not
    draw come free, and fitting them lowered the error (docs/study-lincomb-pca.md)."""
    flat = measured.values.reshape(-1)
    if plan is not None:
        if plan.grid != measured.grid:
            raise ConfigError(f"plan {plan.name} is on {plan.grid}, the scan on {measured.grid}")
        size = plan.grid.size
        bins = np.unique(plan_rows(plan) % size)
        rows = (np.arange(3)[:, None] * size + bins[None, :]).ravel()  # sorted: channel-major
        return rows[np.isfinite(flat[rows])]
    rows = valid_rows(measured.grid)
    rows = rows[np.isfinite(flat[rows])]
    if rows.size > MAX_FIT_ROWS:
        rng = rng or np.random.default_rng(0)
        rows = np.sort(rng.choice(rows, size=MAX_FIT_ROWS, replace=False))
    return rows


def _row_weights(
    rows: np.ndarray, X: np.ndarray, plan: Plan | None, weighting: str
) -> np.ndarray | None:
    """Per-equation weights (len(rows),) for the fit, or None for an unweighted one."""
    if weighting == "unit":
        norms = np.linalg.norm(X, axis=1)
        return 1.0 / np.where(norms > 0, norms, 1.0)
    if weighting == "plan" and plan is not None and "weights" in plan.data:
        drawn = plan_rows(plan)
        w = np.asarray(plan.data["weights"], dtype=np.float64)
        # A channel the plan did not draw takes the mean weight of its bin's drawn rows.
        size = plan.grid.size
        bins, where = np.unique(drawn % size, return_inverse=True)
        per_bin = np.bincount(where, weights=w) / np.bincount(where)
        out = per_bin[np.searchsorted(bins, rows % size)]
        at = np.minimum(np.searchsorted(drawn, rows), drawn.size - 1)
        own = drawn[at] == rows
        out[own] = w[at[own]]
        return out
    return None


def check_corpus(corpus: Any, plan: Plan | None, grid: Any) -> None:
    """Raise ConfigError if there is no corpus, or it is not the plan's or on ``grid``."""
    if corpus is None:
        folder = corpus_folder(plan)
        made = f" (the plan was made from {folder})" if folder else ""
        raise ConfigError(f"this method needs a corpus{made} (brdflab corpus build makes one)")
    if corpus.grid != grid:
        raise ConfigError(f"the corpus is on a {corpus.grid} grid, the measurement on {grid}")
    if plan is None:
        return
    # Lincomb and PCA plans keep the identity under "corpus"; `brdflab analyze`'s CWB plans keep
    # the folder there and the identity under "corpus_identity".
    made_from = plan.meta.get("corpus_identity", plan.meta.get("corpus"))
    if made_from not in (None, corpus.identity):
        raise ConfigError(
            f"plan {plan.name} was made from corpus {str(made_from)[:12]}…, "
            f"not from {corpus.path} ({corpus.identity[:12]}…)"
        )


@method("lincomb")
def lincomb_method(
    measured: TabulatedBrdf,
    *,
    plan: Plan | None = None,
    corpus: Any = None,
    model: str | None = None,
    ridge: float | str | None = None,
    channel_correlation: float | None = None,
    trend: str | None = None,
    weighting: str = "plan",
    rng: np.random.Generator | None = None,
    **_: Any,
) -> TabulatedBrdf:
    """Fit the measured rows with a linear model of the corpus and return it everywhere.

    Parameters
    ----------
    measured : TabulatedBrdf
        Values at measured (bin, channel) rows, NaN elsewhere.
    plan : Plan, keyword-only
        Every channel measured (finite) at its bins is fitted: its own rows, and the channels
        a scan measured beside them (weighted like their bin's drawn rows). Without a plan,
        every finite valid row is (at most :data:`MAX_FIT_ROWS`, drawn with ``rng``).
    corpus : Corpus, keyword-only
        Required; must be the plan's corpus.
    model : {"materials", "tables", "tables-squared"} or None, keyword-only
        None: the plan's ``meta["model"]``; ``"materials"`` for plans made before there was a
        choice and for plan-less fits.
    ridge : float, "loo" or None, keyword-only
        Relative ridge; None: the plan's ``meta["ridge"]``, else :data:`TABLES_RIDGE` for the tables
        model and 0 (the paper's pseudo-inverse) for the materials model (see :func:`fit` and
        :func:`fit_tables`). ``"loo"`` (tables model) chooses it from
        ``core.reconstruction.tables_prior.RIDGE_GRID`` by leave-one-out on the measured rows; with
        more rows than unknowns it falls back to :data:`TABLES_RIDGE`.
    channel_correlation : float or None, keyword-only
        Tables model: prior correlation of the channels' coefficients; None: the plan's
        ``meta["channel_correlation"]``, else :data:`CHANNEL_CORRELATION`.
    trend : {"material", "none"} or None, keyword-only
        Tables models: ``material`` centres the prior on the corpus material that, scaled, best
        explains the rows (``core.reconstruction.tables_prior.nearest_material``), and fits the
        rest; ``none`` centres it on 0. None: the plan's ``meta["trend"]``, else ``none`` (plans
        made before there was a choice). With more rows than unknowns there is no trend.
    weighting : {"plan", "none", "unit"}, keyword-only
        ``plan`` multiplies each equation by the plan's weight for its row (1/√p of the
        draw, :func:`build_plan`; none without a plan or weights); ``none`` fits raw values,
        as the paper; ``unit`` divides each equation by its corpus row norm.
    rng : numpy Generator, keyword-only

    Returns
    -------
    TabulatedBrdf
        Full table (3, n_th, n_td, n_pd) in 1/sr; ``meta`` holds the model, the coefficients
        (materials: (M,); tables: (3, 3·M)), the rows fitted and the ridge used (and for
        the tables model the prior, ``"corpus"`` when the plan stores one, else ``"iid"``,
        and the ``trend`` material's name and ``trend_scale``, or None and 0).
    """
    check_corpus(corpus, plan, measured.grid)
    check_choice("weighting", weighting, WEIGHTINGS)
    plan_model = plan.meta.get("model", "materials") if plan is not None else None
    model = model or plan_model or "materials"
    check_choice("model", model, MODELS)
    # The plan's fit options, norms and prior belong to its own model; another model asked
    # for gets its defaults (its draw weights still apply: they are the rows').
    own = plan is not None and model == plan_model
    pm = plan.meta if own else {}
    pdata = plan.data if own else {}
    if ridge is None:
        ridge = pm.get("ridge", TABLES_RIDGE if model in TABLE_MODELS else 0.0)
    ridge = _ridge_option(ridge)
    if ridge == LOO and model not in TABLE_MODELS:
        raise ConfigError(f"ridge {LOO!r} applies to the tables model only")
    rows = _measured_rows(measured, plan, rng)
    if rows.size < 1:
        raise ConfigError("nothing measured to fit")
    b = measured.values.reshape(-1)[rows]
    size = measured.grid.size
    if model in TABLE_MODELS:
        X = table_rows(corpus, rows % size, squares=model == "tables-squared")
    else:
        X = corpus_rows(corpus, rows)
    scale = _row_weights(rows, X, plan, weighting)
    if scale is not None:
        X, b = X * scale[:, None], b * scale
    meta: dict[str, Any] = {"model": model, "rows": int(rows.size)}
    if model in TABLE_MODELS:
        if "table_norms" in pdata:
            norms = np.asarray(pdata["table_norms"], dtype=np.float64)
        else:  # the tables' norms over the fitted rows stand in for the whole table's
            norms = np.linalg.norm(X, axis=0)
            norms = np.where(norms > 0, norms, 1.0)
        if channel_correlation is None:
            channel_correlation = float(pm.get("channel_correlation", CHANNEL_CORRELATION))
        F = pdata.get("prior_factor")
        trend = trend or pm.get("trend", "none")
        check_choice("trend", trend, TRENDS)
        channels = rows // size
        dual = rows.size < 3 * X.shape[1]
        white = eig = None
        if dual and (ridge == LOO or trend == "material"):
            # The rows in the prior's whitened coordinates and their kernel's eigenvectors,
            # shared by the ridge's choice and the trend's.
            white = X / norms if F is None else (X / norms) @ F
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
            own = X[np.arange(rows.size)[:, None], 3 * np.arange(len(corpus)) + channels[:, None]]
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
            prior=F,
            whitened=white,
        )
        if m >= 0:
            W[np.arange(3), 3 * m + np.arange(3)] += s
        meta.update(channel_correlation=channel_correlation, ridge=ridge)
        meta.update(trend=corpus.names[m] if m >= 0 else None, trend_scale=s)
        meta["prior"] = "iid" if F is None else "corpus"
        meta["coefficients"] = W.tolist()
        values = combine_tables(corpus, W)
    else:
        c = fit(X, b, ridge=ridge)
        meta["ridge"] = ridge
        meta["coefficients"] = c.tolist()
        values = combine(corpus, c)
    return TabulatedBrdf(values, name=measured.name, meta=meta)
