"""Rows of the linear combination: (bin, channel) constraints, their scores and their draw.

A row is one (bin, channel) constraint, numbered ``row = channel · grid.size + bin``. This module
converts between rows, plans and corpus values (:func:`plan_rows`, :func:`corpus_rows`,
:func:`table_rows`), scores rows for a plan's random draw (:data:`SAMPLINGS`: ridge leverage
:func:`bin_leverage` or corpus energy :func:`row_energy`), draws them (:func:`draw_rows`) and
chooses well-conditioned ones by greedy swaps (:func:`select_rows`, :data:`SCALINGS`). Plans are
built from these in ``core.reconstruction.lincomb_plan``; ``core.reconstruction.pca`` uses the
swaps and the energy draw too. Measurements: ``docs/study-lincomb-pca.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from core.errors import ConfigError, check_choice
from core.metrics import cosine_weights, objective_weights
from core.plans import ALL_CHANNELS, Plan
from core.reconstruction.sampling import inclusion_probabilities, systematic_sample
from core.reconstruction.tables_prior import atoms, table_gram

#: Row scalings for judging conditioning: name → normalise rows to unit norm afterwards.
SCALINGS = {"raw": False, "unit": True, "cosine": False, "log": True}
#: Row scores of the plan's random draw: ridge leverage of the bin, or corpus energy of the row.
SAMPLINGS = ("leverage", "energy")
#: λ of the leverage scores, relative to the unit-norm tables' Gram diagonal (chosen in
#: ``docs/study-lincomb-pca.md``).
LEVERAGE_RIDGE = 1e-2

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
        Scale each row to unit norm first, so magnitude does not decide (:data:`SCALINGS`).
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


def row_energy(corpus: Any, *, chunk: int = 1 << 18) -> np.ndarray:
    """Σₘ Pₘ[row]² for every row ``channel · size + bin``: shape (3·grid.size,), float64, sr⁻²."""
    flat = corpus.values.reshape(len(corpus), -1)
    out = np.empty(flat.shape[1])
    for s in range(0, flat.shape[1], chunk):
        block = flat[:, s : s + chunk]
        out[s : s + chunk] = np.einsum("ij,ij->j", block, block)
    return out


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


def draw_rows(
    corpus: Any,
    n: int,
    *,
    objective: str = "relative",
    sampling: str = "leverage",
    mix: float = 0.9,
    leverage_ridge: float = LEVERAGE_RIDGE,
    draw: str = "systematic",
    pool: int | None = None,
    reach: np.ndarray | None = None,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Rows drawn for a plan of ``n`` rows, and each row's fit weight.

    Rows are drawn without replacement with probability p = ``mix`` · score + (1 − ``mix``) ·
    uniform, each with inclusion probability π ≈ k·p (k the rows drawn), and get the fit weight
    1/√(π·N/k) (mean 1, the fit a sketch of the full least-squares problem) times the
    ``objective``'s weight of its bin.

    Parameters
    ----------
    corpus : Corpus
    n : int
        Rows the plan will hold.
    objective : {"relative", "cosine"}, keyword-only
        The error the plan is made to minimise (``core.metrics.OBJECTIVES``): the relative RMS
        of f (the paper's), or of f·cos θi·cos θo, which counts errors by the light they
        reflect rather than at the grazing bins where MERL tables hold most of ‖f‖². With
        ``cosine`` the scores are computed on the cosine-weighted tables, rows at bins whose
        weight is 0 are never drawn, and every fit weight carries its bin's cos θi·cos θo, so
        the reconstruction needs nothing else (with ``lincomb_method``'s default
        ``weighting="plan"``).
    sampling : {"leverage", "energy"}, keyword-only
        Score of the draw: the bin's ridge leverage (:func:`leverage_probabilities`) or the
        row's corpus energy (:func:`row_probabilities`).
    mix : float, keyword-only
        Score share of the sampling distribution: 0 uniform over valid rows, 1 ∝ score.
    leverage_ridge : float, keyword-only
        λ of the leverage scores.
    draw : {"systematic", "random"}, keyword-only
        ``systematic`` spreads the draw over the table in bin-major order
        (:func:`core.reconstruction.sampling.systematic_sample`); ``random`` is ``rng.choice``
        with p (the first version).
    pool : int or None, keyword-only
        Rows to draw (at least ``n``, at most the rows that can be drawn); None: ``n``.
    reach : ndarray of bool, shape ``corpus.grid.shape``, or None, keyword-only
        Bins a rig measures (``core.acquisition.arm_angles.reach``): rows are drawn there only.
    rng : numpy Generator, keyword-only

    Returns
    -------
    rows : ndarray of int64, shape (k,), sorted
    weights : ndarray of float64, shape (k,)

    Raises
    ------
    ConfigError
        A reach mask of the wrong shape, or fewer than ``n`` rows that can be drawn.
    """
    grid = corpus.grid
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
    k = min(max(n if pool is None else pool, n), int(np.count_nonzero(p > 0)))
    if draw == "random":
        pick = rng.choice(every.size, size=k, replace=False, p=p)
        pick = pick[np.argsort(every[pick])]
        weights = 1.0 / np.sqrt(p[pick] * every.size)
    else:
        pi = inclusion_probabilities(p, k)
        bin_major = np.lexsort((every // grid.size, every % grid.size))
        pick = systematic_sample(pi, order=bin_major, rng=rng)  # sorted, as ``every`` is
        weights = 1.0 / np.sqrt(pi[pick] * every.size / k)
    rows = every[pick]
    return rows, weights * c[rows % grid.size]
