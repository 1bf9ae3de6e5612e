"""A new BRDF as a linear combination of corpus BRDFs (Matusik et al. 2003, section 7).

Rows of the corpus matrix P are constraints — one (bin, channel) each, numbered
``row = channel · grid.size + bin`` — and columns are corpus materials. A plan picks ``n``
rows X; the coefficients are the least-squares solution of X c ≈ b from the ``n`` measured
values b, and the estimate is P c over the whole table. Rows are chosen by greedy swaps that
lower the condition number (largest over smallest eigenvalue) of XᵀX.

Row scaling matters (REFERENCE.md): on raw values the criterion chases the specular peak.
:data:`SCALINGS` are the ways rows can be scaled before conditioning is judged; ``"unit"``
(every row scaled to unit norm across the corpus, so a constraint counts by its *shape*
across materials, not its magnitude) measured best on the held-out MERL materials
(``docs/study-lincomb-pca.md``). The fit can use the same scaling (``weighting="unit"``):
a row-weighted least squares in which the peak rows do not dominate.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .brdf import TabulatedBrdf
from .errors import ConfigError
from .metrics import cosine_weights
from .plans import ALL_CHANNELS, Plan
from .reconstruct import method

#: Row scalings for judging conditioning: name → normalise rows to unit norm afterwards.
SCALINGS = {"raw": False, "unit": True, "cosine": False, "log": True}
#: Row weightings of the fit: ``plan`` (the plan's ``data["weights"]``, else none), ``none``
#: (the paper's pseudo-inverse on raw values), ``unit`` (1/‖row‖ across the corpus).
WEIGHTINGS = ("plan", "none", "unit")
#: Most rows a plan-less fit gathers from a measured table (drawn at random beyond that).
MAX_FIT_ROWS = 200_000

Progress = Callable[[int, int, float], None]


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
    progress: Progress | None = None,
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
    if scaling not in SCALINGS:
        raise ConfigError(f"unknown scaling {scaling!r}; choose from {', '.join(SCALINGS)}")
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


# -- plan and method -------------------------------------------------------------------------------


def row_probabilities(corpus: Any, *, mix: float) -> tuple[np.ndarray, np.ndarray]:
    """The valid rows and a sampling distribution over them.

    ``p = mix · energy/Σ energy + (1 − mix) · uniform``, energy = Σₘ Pₘ[row]²
    (:func:`row_energy`). Drawing rows ∝ energy and weighting each equation by 1/√p makes
    the fit a sketch of the full least-squares problem (the peak rows, which hold most of a
    BRDF's energy, are drawn as often as they matter); the uniform part keeps every region
    of the table represented.

    Returns
    -------
    rows : ndarray of int64, shape (3·n_valid,)
    p : ndarray of float64, same shape, sums to 1
    """
    if not 0.0 <= mix <= 1.0:
        raise ValueError(f"mix must lie in [0, 1], got {mix}")
    rows = valid_rows(corpus.grid)
    energy = row_energy(corpus)[rows]
    p = (1.0 - mix) / rows.size + mix * energy / energy.sum()
    return rows, p / p.sum()


def build_plan(
    corpus: Any,
    n: int = 800,
    *,
    scaling: str = "unit",
    mix: float = 0.5,
    swaps: int = 0,
    candidates: int = 64,
    screen: int = 1024,
    pool: int = 200_000,
    rng: np.random.Generator,
    progress: Progress | None = None,
    name: str = "lincomb-800",
) -> Plan:
    """A plan of ``n`` (bin, channel) constraints for the linear-combination method.

    A candidate pool of valid rows is drawn by :func:`row_probabilities`; every candidate
    gets the fit weight 1/√p (mean 1). The weighted rows are scaled (``scaling``) and ``n``
    of them chosen by greedy swaps (:func:`select_rows`).

    Parameters
    ----------
    corpus : Corpus
    n : int
        Scalar measurements (paper: 800); at least ``len(corpus)``.
    scaling : str, keyword-only
        A key of :data:`SCALINGS`, applied to the weighted rows.
    mix : float, keyword-only
        Energy share of the sampling distribution: 0 uniform over valid rows, 1 ∝ energy.
    swaps, candidates, screen : int, keyword-only
        Passed to :func:`select_rows`; ``swaps=0`` (the default) keeps the random draw:
        on the MERL corpus 1,000 swaps cut cond(XᵀX) of the unit rows 30-fold but did not
        lower the held-out error, and took minutes (``docs/study-lincomb-pca.md``).
    pool : int, keyword-only
        Candidate rows drawn (without replacement) from the 3·n_valid valid rows.
    rng : numpy Generator, keyword-only
    progress : callable(done, total, condition), keyword-only
    name : str, keyword-only

    Returns
    -------
    Plan
        method ``"lincomb"``, one channel per row, ``data["weights"]`` (n,) the fit weight of
        each row in plan order (sorted rows ``channel · size + bin``); ``meta`` holds the corpus
        identity and names, n, the options and the final condition numbers of the scaled
        rows (``condition``) and of the weighted rows the fit solves (``condition_fit``).
    """
    grid = corpus.grid
    every, p = row_probabilities(corpus, mix=mix)
    pick = rng.choice(every.size, size=min(pool, every.size), replace=False, p=p)
    pick = pick[np.argsort(every[pick])]
    cand, weights = every[pick], 1.0 / np.sqrt(p[pick] * every.size)
    X = corpus_rows(corpus, cand) * weights[:, None]
    keep = np.linalg.norm(X, axis=1) > 0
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
    meta = {
        "corpus": corpus.identity,
        "corpus_names": list(corpus.names),
        "n": int(n),
        "scaling": scaling,
        "mix": float(mix),
        "swaps": int(swaps),
        "candidates": int(candidates),
        "screen": int(screen),
        "pool": int(cand.size),
        "condition": condition(scaled),
        "condition_fit": condition(X[picked]),
    }
    data = {"weights": weights[picked]}
    return Plan(name, "lincomb", grid, bins, channels, data=data, meta=meta)


def _measured_rows(
    measured: TabulatedBrdf, plan: Plan | None, rng: np.random.Generator | None
) -> np.ndarray:
    """Rows to fit: the plan's where measured, else every finite valid row (capped)."""
    flat = measured.values.reshape(-1)
    if plan is not None:
        if plan.grid != measured.grid:
            raise ConfigError(f"plan {plan.name} is on {plan.grid}, the scan on {measured.grid}")
        rows = plan_rows(plan)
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
        all_rows = plan_rows(plan)
        return np.asarray(plan.data["weights"], dtype=np.float64)[np.searchsorted(all_rows, rows)]
    return None


def check_corpus(corpus: Any, plan: Plan | None, grid: Any) -> None:
    """Raise ConfigError if there is no corpus, or it is not the plan's or on ``grid``."""
    if corpus is None:
        raise ConfigError("this method needs a corpus (build one with corpus build)")
    if corpus.grid != grid:
        raise ConfigError(f"corpus on {corpus.grid}, the scan on {grid}")
    if plan is not None and plan.meta.get("corpus") not in (None, corpus.identity):
        raise ConfigError(
            f"plan {plan.name} was made from corpus {str(plan.meta['corpus'])[:12]}…, "
            f"not from {corpus.path} ({corpus.identity[:12]}…)"
        )


@method("lincomb")
def lincomb_method(
    measured: TabulatedBrdf,
    *,
    plan: Plan | None = None,
    corpus: Any = None,
    ridge: float = 0.0,
    weighting: str = "plan",
    rng: np.random.Generator | None = None,
    **_: Any,
) -> TabulatedBrdf:
    """Fit the measured rows as a combination of the corpus BRDFs and return P c everywhere.

    Parameters
    ----------
    measured : TabulatedBrdf
        Values at measured (bin, channel) rows, NaN elsewhere.
    plan : Plan, keyword-only
        Its rows are fitted (where finite); without a plan every finite valid row is
        (at most :data:`MAX_FIT_ROWS`, drawn with ``rng``).
    corpus : Corpus, keyword-only
        Required; must be the plan's corpus.
    ridge : float, keyword-only
        0 for the pseudo-inverse (paper), > 0 for ridge (see :func:`fit`).
    weighting : {"plan", "none", "unit"}, keyword-only
        ``plan`` multiplies each equation by the plan's weight for its row (1/√p of the
        draw, :func:`build_plan`; none without a plan or weights); ``none`` fits raw values,
        as the paper; ``unit`` divides each equation by its corpus row norm.
    rng : numpy Generator, keyword-only

    Returns
    -------
    TabulatedBrdf
        Full table (3, n_th, n_td, n_pd) in 1/sr; ``meta`` holds the coefficients.
    """
    check_corpus(corpus, plan, measured.grid)
    if weighting not in WEIGHTINGS:
        raise ConfigError(f"unknown weighting {weighting!r}; choose from {', '.join(WEIGHTINGS)}")
    rows = _measured_rows(measured, plan, rng)
    if rows.size < 1:
        raise ConfigError("nothing measured to fit")
    X = corpus_rows(corpus, rows)
    b = measured.values.reshape(-1)[rows]
    scale = _row_weights(rows, X, plan, weighting)
    if scale is not None:
        X, b = X * scale[:, None], b * scale
    c = fit(X, b, ridge=ridge)
    meta = {"coefficients": c.tolist(), "rows": int(rows.size), "ridge": ridge}
    return TabulatedBrdf(combine(corpus, c), name=measured.name, meta=meta)
