"""A new BRDF as a linear combination of corpus BRDFs (Matusik et al. 2003, section 7).

Rows of the corpus matrix P are constraints — one (bin, channel) each — and columns
are corpus materials. A plan picks ``n`` rows X; coefficients are the least-squares
solution of X c ≈ b from the ``n`` measured values b. Rows are chosen by greedy swaps
that lower the condition number (largest over smallest eigenvalue) of XᵀX.

Row scaling matters (REFERENCE.md): on raw values the criterion chases the specular
peak. Conditioning is judged on rows scaled to unit norm across the corpus, so every
constraint counts by its *shape* across materials, not by its magnitude.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def _unit_rows(rows: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(rows, axis=1, keepdims=True)
    return rows / np.where(norms > 0, norms, 1.0)


def condition(rows: np.ndarray) -> float:
    """Ratio of largest to smallest eigenvalue of XᵀX for rows X (n, m)."""
    ev = np.linalg.eigvalsh(rows.T.astype(np.float64) @ rows.astype(np.float64))
    return float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf


def select_rows(
    P: np.ndarray,
    n: int,
    *,
    swaps: int = 2000,
    candidates: int = 64,
    rng: np.random.Generator,
    progress: Callable[[int, int, float], None] | None = None,
) -> np.ndarray:
    """Choose ``n`` well-conditioned rows of the corpus matrix by greedy swaps.

    Parameters
    ----------
    P : ndarray, shape (n_rows, n_materials)
        Corpus matrix, one row per (bin, channel) constraint.
    n : int
        Number of rows to pick (paper: 800).
    swaps : int, keyword-only
        Swap attempts. Each tries one row inside against ``candidates`` rows outside
        and keeps the best if it lowers the condition number.
    candidates : int, keyword-only
    rng : numpy Generator, keyword-only
    progress : callable(done, total, condition), keyword-only

    Returns
    -------
    ndarray of int64, shape (n,), row indices into P (sorted).
    """
    if n < P.shape[1]:
        raise ValueError(f"need at least as many rows ({n}) as corpus materials ({P.shape[1]})")
    U = _unit_rows(np.asarray(P, dtype=np.float64))
    chosen = rng.choice(U.shape[0], size=n, replace=False)
    inside = np.zeros(U.shape[0], dtype=bool)
    inside[chosen] = True
    G = U[chosen].T @ U[chosen]
    best = _cond_of_gram(G)
    for attempt in range(1, swaps + 1):
        pos = int(rng.integers(n))
        out_row = U[chosen[pos]]
        pool = rng.integers(U.shape[0], size=candidates)
        pool = pool[~inside[pool]]
        base = G - np.outer(out_row, out_row)
        trial_best, trial_row = best, -1
        for r in pool:
            c = _cond_of_gram(base + np.outer(U[r], U[r]))
            if c < trial_best:
                trial_best, trial_row = c, int(r)
        if trial_row >= 0:
            inside[chosen[pos]] = False
            inside[trial_row] = True
            chosen[pos] = trial_row
            G = base + np.outer(U[trial_row], U[trial_row])
            best = trial_best
        if progress is not None:
            progress(attempt, swaps, best)
    return np.sort(chosen).astype(np.int64)


def _cond_of_gram(G: np.ndarray) -> float:
    ev = np.linalg.eigvalsh(G)
    return float(ev[-1] / ev[0]) if ev[0] > 1e-300 else np.inf


def fit(X: np.ndarray, b: np.ndarray, *, ridge: float = 0.0) -> np.ndarray:
    """Coefficients c minimising ‖X c − b‖² + ridge·‖X‖²_F/m·‖c‖².

    Parameters
    ----------
    X : ndarray, shape (n, m)
        Corpus values at the measured constraints.
    b : ndarray, shape (n,)
        Measured values at the same constraints.
    ridge : float, keyword-only
        0 gives the paper's pseudo-inverse solution; > 0 a ridge-regularised one,
        relative to the mean squared column norm so it does not depend on units.

    Returns
    -------
    ndarray, shape (m,)
    """
    X = np.asarray(X, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if ridge <= 0:
        return np.linalg.pinv(X) @ b
    lam = ridge * np.sum(X**2) / X.shape[1]
    return np.linalg.solve(X.T @ X + lam * np.eye(X.shape[1]), X.T @ b)
