"""Sample any BRDF function onto a half/diff grid."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from core.brdf import TabulatedBrdf
from core.coords import from_half_diff
from core.grid import MERL_GRID, TABULATION, Grid

#: Bins evaluated per call, to bound memory at full resolution (~100 MB of temporaries).
CHUNK = 1 << 18


def tabulate(
    fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
    grid: Grid = MERL_GRID,
    *,
    name: str = "",
    invalid: float = np.nan,
    meta: dict | None = None,
) -> TabulatedBrdf:
    """Tabulate ``fn(wi, wo) -> (N, 3)`` at the grid's tabulation points.

    Each bin's value is taken at its lower edge (``core.grid``) where both directions are above
    the horizon there, else at a valid point inside the bin (``Grid.tabulation_points``), so
    that every bin a valid direction pair can reach (``Grid.reachable``) holds the material's
    value there.

    Parameters
    ----------
    fn : callable
        Vectorised BRDF, directions (N, 3) in, RGB values (N, 3) in 1/sr out;
        a :class:`core.materials.models.base.Material`'s ``eval`` for instance.
    grid : Grid
    name : str, keyword-only
    invalid : float, keyword-only
        Value of bins that hold no physically valid point (``grid.reachable`` false):
        NaN (unmeasured, the default) or 0.
    meta : dict, keyword-only

    Returns
    -------
    TabulatedBrdf
        Values (3, n_th, n_td, n_pd).
    """
    th, td, pd = (a.ravel() for a in grid.tabulation_points())
    flat = np.empty((3, grid.size))
    reach = grid.reachable.ravel()
    idx = np.flatnonzero(reach)
    for start in range(0, idx.size, CHUNK):
        sl = idx[start : start + CHUNK]
        wi, wo = from_half_diff(th[sl], td[sl], pd[sl])
        flat[:, sl] = np.asarray(fn(wi, wo), dtype=np.float64).T
    flat[:, ~reach] = invalid
    meta = {"tabulation": TABULATION, **(meta or {})}
    return TabulatedBrdf(flat.reshape(3, *grid.shape), name=name, meta=meta)


def fill_up_theta_d(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Each bin's value, or where it is not ``known`` the value of the nearest known bin below it
    in θd (same θh and φd); NaN where there is none.

    Parameters
    ----------
    values : ndarray, shape (3, n_th, n_td, n_pd)
    known : ndarray of bool, shape (n_th, n_td, n_pd) or (3, n_th, n_td, n_pd)

    Returns
    -------
    ndarray, shape of ``values``, float64.
    """
    values = np.asarray(values, dtype=np.float64)
    known = np.broadcast_to(known, values.shape)
    n_td = values.shape[2]
    # The index of the last known θd at or below each bin, per (channel, θh, φd): a forward fill.
    idx = np.where(known, np.arange(n_td)[None, None, :, None], -1)
    idx = np.maximum.accumulate(idx, axis=2)
    out = np.take_along_axis(values, np.maximum(idx, 0), axis=2)
    return np.where(idx >= 0, out, np.nan)


def extend_to_reachable(values: np.ndarray, grid: Grid) -> np.ndarray:
    """A table of values on ``grid.valid`` bins, extended to every ``grid.reachable`` bin.

    A bin whose centre is below the horizon but that holds a valid point (2,612 near-grazing
    bins of MERL's grid) is where a renderer's lookup of some valid direction pairs lands; it
    takes the value of the nearest valid bin below it in θd, so that no such lookup reads
    "unmeasured". Other bins are NaN.

    Parameters
    ----------
    values : ndarray, shape (3, n_th, n_td, n_pd)
        Finite on valid bins.
    grid : Grid

    Returns
    -------
    ndarray, shape of ``values``, float64.
    """
    known = grid.valid & np.all(np.isfinite(values), axis=0)
    return np.where(grid.reachable, fill_up_theta_d(values, known), np.nan)


def _next(values: np.ndarray, axis: int, wrap: bool) -> np.ndarray:
    """``values`` shifted by one bin up ``axis`` (from the end): the last bin repeats, or wraps."""
    if wrap:
        return np.roll(values, -1, axis=axis)
    head = np.take(values, np.arange(1, values.shape[axis]), axis=axis)
    return np.concatenate([head, np.take(values, [-1], axis=axis)], axis=axis)


def cell_means(values: np.ndarray) -> np.ndarray:
    """The mean over each bin of the field a table's trilinear lookup draws.

    A table's value sits at its bin's lower edge (``core.grid``), and between those positions a
    renderer interpolates (:meth:`core.brdf.TabulatedBrdf.eval_trilinear`: θh in its square-root
    index space, φd wrapping). Pixels that fall evenly over a bin see that field averaged over
    the bin: the mean of the bin's eight corners, its own value and its upper neighbours' (the
    last θh and θd bins their own; unmeasured corners left out, as the lookup leaves them out).
    That, not the lower-edge value, is what a photo measures of a continuous BRDF.
    :func:`field_at` is the same where the pixels do not fall evenly.

    Parameters
    ----------
    values : ndarray, shape (..., n_th, n_td, n_pd)
        NaN where unmeasured.

    Returns
    -------
    ndarray, same shape, float64
        NaN where no corner is measured.
    """
    v = np.asarray(values, dtype=np.float64)
    total = np.where(np.isfinite(v), v, 0.0)
    count = np.isfinite(v).astype(np.float64)
    for axis, wrap in ((-3, False), (-2, False), (-1, True)):  # pairwise sums: eight corners
        total = total + _next(total, axis, wrap)
        count = count + _next(count, axis, wrap)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def field_at(values: np.ndarray, offsets: np.ndarray | None) -> np.ndarray:
    """The trilinear field of a table at a position within each bin.

    Parameters
    ----------
    values : ndarray, shape (..., n_th, n_td, n_pd)
        NaN where unmeasured (left out, the other corners' weights renormalised).
    offsets : ndarray, shape (3, n_th, n_td, n_pd), or None
        Per bin, the position within it along θh (square-root index space), θd and φd, in
        [0, 1] of a bin; NaN means 0.5. Shape (C, 3, n_th, n_td, n_pd): per channel of
        ``values`` (C, n_th, n_td, n_pd). None: 0.5 everywhere (what :func:`cell_means` gives,
        faster). The field at the mean position of a bin's samples is, to first order, the
        mean of what they see.

    Returns
    -------
    ndarray, same shape as ``values``, float64
    """
    v = np.asarray(values, dtype=np.float64)
    if offsets is not None and np.ndim(offsets) == 5:  # per channel
        return np.stack([field_at(v[c], offsets[c]) for c in range(v.shape[0])])
    shape = v.shape[-3:]
    index, weight = corner_weights(shape, np.arange(int(np.prod(shape))), offsets)
    return blend_corners(v.reshape(*v.shape[:-3], -1), index, weight).reshape(v.shape)


def corner_weights(
    shape: tuple[int, int, int], bins: np.ndarray, offsets: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """The eight corners of :func:`field_at` for flat ``bins``: their flat indices and weights.

    Parameters
    ----------
    shape : (n_th, n_td, n_pd)
    bins : ndarray of int, (n,)
        Flat indices within one channel.
    offsets : ndarray (3, *shape) or None
        As :func:`field_at`'s.

    Returns
    -------
    index : ndarray, shape (8, n), int64
        Each axis either the bin itself or the next one up (the last θh and θd bins their own,
        φd wrapping).
    weight : ndarray, shape (8, n), float64
        Summing to 1 per bin (:func:`blend_corners` renormalises over those that hold a value).
    """
    bins = np.asarray(bins, dtype=np.int64)
    n_th, n_td, n_pd = shape
    i, j, k = np.unravel_index(bins, shape)
    if offsets is None:
        t = [np.full(bins.size, 0.5)] * 3
    else:
        o = np.asarray(offsets).reshape(3, -1)[:, bins].astype(np.float64)
        t = [np.where(np.isfinite(o[a]), o[a], 0.5) for a in range(3)]
    index, weight = [], []
    for di in (0, 1):
        for dj in (0, 1):
            for dk in (0, 1):
                ii = np.minimum(i + di, n_th - 1)
                jj = np.minimum(j + dj, n_td - 1)
                kk = (k + dk) % n_pd
                index.append((ii * n_td + jj) * n_pd + kk)
                w = 1.0
                for d, tt in zip((di, dj, dk), t, strict=True):
                    w = w * (tt if d else 1.0 - tt)
                weight.append(w)
    return np.stack(index), np.stack(weight)


def blend_corners(
    flat_values: np.ndarray,
    index: np.ndarray,
    weight: np.ndarray,
    usable: np.ndarray | None = None,
) -> np.ndarray:
    """Σ weight·value over :func:`corner_weights`'s corners that hold a value, renormalised.

    Parameters
    ----------
    flat_values : ndarray, shape (..., size)
        One channel block (or several) flattened; NaN where unmeasured.
    index, weight : ndarray, shape (8, n)
    usable : ndarray of bool, shape (size,), optional
        Bins that may serve as corners (e.g. the grid's valid ones); default every finite one.

    Returns
    -------
    ndarray, shape (..., n), float64
        NaN where no corner holds a value.
    """
    v = np.asarray(flat_values, dtype=np.float64)[..., index]  # (..., 8, n)
    ok = np.isfinite(v)
    if usable is not None:
        ok &= np.asarray(usable)[index]
    w = np.where(ok, weight, 0.0)
    total = w.sum(axis=-2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, (w * np.where(ok, v, 0.0)).sum(axis=-2) / total, np.nan)
