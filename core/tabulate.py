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
    for axis, wrap in ((-3, False), (-2, False), (-1, True)):
        total = total + _next(total, axis, wrap)
        count = count + _next(count, axis, wrap)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)
