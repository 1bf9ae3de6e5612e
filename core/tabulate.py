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
