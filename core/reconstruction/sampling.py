"""Unequal-probability sampling without replacement: inclusion probabilities and systematic draws.

A plan that draws ``n`` rows with probabilities p and weights each equation by 1/√π (π the
row's inclusion probability) makes its least-squares fit a sketch of the fit to every row.
:func:`systematic_sample` draws them *systematically*: the rows are laid end to end in a given
order, each taking a length π, and one random offset u picks the rows under u, u + 1, …,
u + n − 1. Every row keeps its inclusion probability π, and the draw is spread evenly along the
order (a bin-major order spreads it over the table), which lowers the sketch's variance. On the
MERL corpus it took the linear combination from 2.58 to 2.52 % median at 800 samples
(``docs/study-lincomb-pca.md``).
"""

from __future__ import annotations

import numpy as np

#: Ways of drawing rows with given probabilities (the ``draw`` of
#: ``core.reconstruction.lincomb_plan.build_plan``).
DRAWS = ("systematic", "random")


def inclusion_probabilities(p: np.ndarray, n: int) -> np.ndarray:
    """Inclusion probabilities π of an ``n``-row draw with selection probabilities p.

    π = min(1, c·p) with c chosen so that Σπ = n: rows whose share would exceed one are taken
    for certain, and the rest share the remaining draws in proportion to p.

    Parameters
    ----------
    p : ndarray, shape (N,)
        Non-negative selection probabilities (need not sum to 1).
    n : int
        Rows to draw, 0 < n ≤ number of rows with p > 0.

    Returns
    -------
    ndarray of float64, shape (N,), in [0, 1], summing to n.

    Raises
    ------
    ValueError
        n outside (0, count of p > 0].
    """
    p = np.asarray(p, dtype=np.float64)
    if not 0 < n <= np.count_nonzero(p > 0):
        raise ValueError(f"cannot draw {n} rows from {np.count_nonzero(p > 0)} with p > 0")
    certain = np.zeros(p.shape, dtype=bool)
    while True:  # each pass fixes at least one more certain row, or stops
        left = n - certain.sum()
        if left == 0:  # every row with p > 0 is certain; the rest are never drawn
            return certain.astype(np.float64)
        rest = p[~certain].sum()
        pi = np.where(certain, 1.0, p * left / rest)
        over = ~certain & (pi >= 1.0)
        if not over.any():
            return pi
        certain |= over


def systematic_sample(
    pi: np.ndarray, *, order: np.ndarray | None = None, rng: np.random.Generator
) -> np.ndarray:
    """Systematic draw of round(Σπ) distinct rows with inclusion probabilities π.

    Parameters
    ----------
    pi : ndarray, shape (N,)
        Inclusion probabilities in [0, 1] (:func:`inclusion_probabilities`).
    order : ndarray of int, shape (N,), keyword-only
        The order the rows are laid out in (a permutation); None: their index order.
    rng : numpy Generator, keyword-only

    Returns
    -------
    ndarray of int64, sorted row indices into ``pi``.
    """
    pi = np.asarray(pi, dtype=np.float64)
    order = np.arange(pi.size) if order is None else np.asarray(order)
    ends = np.cumsum(pi[order])
    n = round(float(ends[-1]))
    hits = np.searchsorted(ends, rng.uniform() + np.arange(n), side="right")
    # π ≤ 1 puts at most one point in each row's interval; the clip guards float round-off.
    return np.sort(order[np.minimum(hits, pi.size - 1)]).astype(np.int64)
