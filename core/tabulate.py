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
    """Tabulate ``fn(wi, wo) -> (N, 3)`` at the grid's lower-edge positions.

    Parameters
    ----------
    fn : callable
        Vectorised BRDF, directions (N, 3) in, RGB values (N, 3) in 1/sr out;
        a :class:`core.materials.models.base.Material`'s ``eval`` for instance.
    grid : Grid
    name : str, keyword-only
    invalid : float, keyword-only
        Value of bins that are not physically valid (``grid.valid`` false):
        NaN (unmeasured, the default) or 0.
    meta : dict, keyword-only

    Returns
    -------
    TabulatedBrdf
        Values (3, n_th, n_td, n_pd).
    """
    th, td, pd = grid.positions()
    flat = np.empty((3, grid.size))
    valid = grid.valid.ravel()
    idx = np.flatnonzero(valid)
    i_th, i_td, i_pd = grid.unravel(idx)
    for start in range(0, idx.size, CHUNK):
        sl = slice(start, start + CHUNK)
        wi, wo = from_half_diff(th[i_th[sl]], td[i_td[sl]], pd[i_pd[sl]])
        flat[:, idx[sl]] = np.asarray(fn(wi, wo), dtype=np.float64).T
    flat[:, ~valid] = invalid
    meta = {"tabulation": TABULATION, **(meta or {})}
    return TabulatedBrdf(flat.reshape(3, *grid.shape), name=name, meta=meta)
