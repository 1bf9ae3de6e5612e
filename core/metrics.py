"""Error metrics of an estimated BRDF table against a known one (docs/architecture.md).

All metrics use the same bins: physically valid (``grid.valid``) and measured (finite in every
channel) in both tables; :func:`compared_bins` builds that mask and nothing else does.

- :func:`relative_rms`: ‖f̂ − f‖ / ‖f‖ over the bins and channels (our reading of the paper's %).
- :func:`cosine_weighted_rms`: the same for f·cos θi·cos θo, so errors at grazing angles,
  which contribute little reflected light, count less than errors near the normal.
- :func:`log_rmse`: RMSE of ln(1 + f·cos θi·cos θo), which keeps the specular peak from
  dominating (after Nielsen, Jensen and Ramamoorthi 2015).

The cosines are taken at each bin's tabulation position (``core.grid``, lower edges), the
place where the table's value stands, and clipped at 0.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from core.brdf import TabulatedBrdf
from core.coords import cosines
from core.errors import ConfigError, check_choice
from core.grid import Grid

BrdfLike = TabulatedBrdf | np.ndarray


@lru_cache(maxsize=8)
def cosine_weights(grid: Grid) -> np.ndarray:
    """cos θi · cos θo at every bin's tabulation position, clipped at 0.

    Parameters
    ----------
    grid : Grid

    Returns
    -------
    ndarray, shape ``grid.shape``, float64, read-only
        Dimensionless weights in [0, 1]; computed once per grid.
    """
    cos_i, cos_o = cosines(*grid.mesh())
    w = np.clip(cos_i, 0.0, None) * np.clip(cos_o, 0.0, None)
    w.setflags(write=False)
    return w


#: Metrics a fit can be made to minimise (the ``objective`` of
#: ``core.reconstruction.lincomb_plan.build_plan``): the relative RMS of f (:func:`relative_rms`)
#: or of f·cos θi·cos θo (:func:`cosine_weighted_rms`).
OBJECTIVES = ("relative", "cosine")


@lru_cache(maxsize=8)
def objective_weights(grid: Grid, objective: str) -> np.ndarray:
    """Per-bin factor c with the objective's error ‖(f̂ − f)·c‖² summed over the valid bins.

    Parameters
    ----------
    grid : Grid
    objective : {"relative", "cosine"}
        One of :data:`OBJECTIVES`: c = 1, or c = cos θi·cos θo (:func:`cosine_weights`).

    Returns
    -------
    ndarray, shape (grid.size,), float64, read-only
        Dimensionless, 0 at invalid bins.

    Raises
    ------
    ConfigError
        Unknown objective.
    """
    check_choice("objective", objective, OBJECTIVES)
    c = grid.valid.ravel().astype(np.float64)
    if objective == "cosine":
        c = c * cosine_weights(grid).ravel()
    c.setflags(write=False)
    return c


def _values(x: BrdfLike, what: str) -> np.ndarray:
    values = x.values if isinstance(x, TabulatedBrdf) else np.asarray(x, dtype=np.float64)
    if values.ndim != 4 or values.shape[0] != 3:
        raise ConfigError(
            f"{what}: expected values of shape (3, n_th, n_td, n_pd), got {values.shape}"
        )
    return values


@lru_cache(maxsize=8)
def _shared_grid(shape: tuple[int, int, int]) -> Grid:
    # One Grid per shape, so its cached ``valid`` mask is built once, not per comparison.
    return Grid(*shape)


def _grid_of(estimate: np.ndarray, truth: np.ndarray) -> Grid:
    if estimate.shape != truth.shape:
        raise ConfigError(
            f"grids differ: estimate {Grid(*estimate.shape[1:])}, truth {Grid(*truth.shape[1:])}"
        )
    return _shared_grid(truth.shape[1:])


def compared_bins(estimate: BrdfLike, truth: BrdfLike) -> np.ndarray:
    """The bins every metric uses: valid and measured in both tables.

    Parameters
    ----------
    estimate, truth : TabulatedBrdf or ndarray, shape (3, n_th, n_td, n_pd)

    Returns
    -------
    ndarray of bool, shape (n_th, n_td, n_pd)

    Raises
    ------
    ConfigError
        The two tables are not on the same grid, or have the wrong shape.
    """
    a = _values(estimate, "estimate")
    b = _values(truth, "truth")
    grid = _grid_of(a, b)
    return grid.valid & np.all(np.isfinite(a), axis=0) & np.all(np.isfinite(b), axis=0)


def _gather(estimate: BrdfLike, truth: BrdfLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f̂, f, cos θi·cos θo) on the compared bins: shapes (3, M), (3, M), (M,)."""
    mask = compared_bins(estimate, truth)
    if not mask.any():
        raise ConfigError("no bin is both physically valid and measured in both tables")
    a = _values(estimate, "estimate")[:, mask]
    b = _values(truth, "truth")[:, mask]
    return a, b, cosine_weights(_shared_grid(mask.shape))[mask]


def _ratio(parts: tuple[np.ndarray, np.ndarray], per_channel: bool) -> float | np.ndarray:
    """sqrt(num / den) per channel, or of the sums over channels."""
    num, den = parts if per_channel else (parts[0].sum(), parts[1].sum())
    # A black truth has no scale: zero error is 0, any error is infinitely wrong.
    safe = np.where(den > 0, den, 1.0)
    out = np.where(den > 0, np.sqrt(num / safe), np.where(num > 0, np.inf, 0.0))
    return out if per_channel else float(out)


# Each metric as per-channel (numerator, denominator) sums of squares over the compared bins,
# from f̂, f (3, M) and c = cos θi·cos θo (M,), so overall and per-channel values share one pass.


def _rel_parts(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return ((a - b) ** 2).sum(axis=1), (b**2).sum(axis=1)


def _cos_parts(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (((a - b) * w) ** 2).sum(axis=1), ((b * w) ** 2).sum(axis=1)


def _log_parts(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # Clip negatives (a reconstruction's undershoot): no BRDF is negative, and log1p needs > -1.
    d = np.log1p(np.clip(a, 0.0, None) * w) - np.log1p(np.clip(b, 0.0, None) * w)
    return (d**2).sum(axis=1), np.full(3, float(w.size))


_METRICS = {"relative_rms": _rel_parts, "cosine_weighted_rms": _cos_parts, "log_rmse": _log_parts}


def relative_rms(
    estimate: BrdfLike, truth: BrdfLike, *, per_channel: bool = False
) -> float | np.ndarray:
    """Relative RMS error ‖f̂ − f‖ / ‖f‖ on the compared bins.

    Parameters
    ----------
    estimate, truth : TabulatedBrdf or ndarray, shape (3, n_th, n_td, n_pd)
        BRDF values in 1/sr; ``truth`` is the reference.
    per_channel : bool, keyword-only
        One value per channel (R, G, B) instead of one over all channels.

    Returns
    -------
    float or ndarray, shape (3,)
        Dimensionless (0.01 is 1 %); ``inf`` if the truth is black and the estimate is not.

    Raises
    ------
    ConfigError
        Different grids, wrong shapes, or no bin to compare.
    """
    return _ratio(_rel_parts(*_gather(estimate, truth)), per_channel)


def cosine_weighted_rms(
    estimate: BrdfLike, truth: BrdfLike, *, per_channel: bool = False
) -> float | np.ndarray:
    """Relative RMS error of f·cos θi·cos θo: ‖(f̂ − f)·c‖ / ‖f·c‖ with c = cos θi·cos θo.

    Parameters, returns and raises as :func:`relative_rms`.
    """
    return _ratio(_cos_parts(*_gather(estimate, truth)), per_channel)


def log_rmse(
    estimate: BrdfLike, truth: BrdfLike, *, per_channel: bool = False
) -> float | np.ndarray:
    """RMSE of ln(1 + f·cos θi·cos θo) on the compared bins, over bins and channels.

    Negative values are clipped to 0 first. Parameters and raises as :func:`relative_rms`;
    the result is in natural-log units.
    """
    return _ratio(_log_parts(*_gather(estimate, truth)), per_channel)


def compare(estimate: BrdfLike, truth: BrdfLike) -> dict:
    """All three metrics, overall and per channel, and the number of bins they used.

    Parameters
    ----------
    estimate, truth : TabulatedBrdf or ndarray, shape (3, n_th, n_td, n_pd)
        ``truth`` is the reference.

    Returns
    -------
    dict
        ``{"bins": int, "relative_rms": float, "cosine_weighted_rms": float,
        "log_rmse": float, "per_channel": {metric: [R, G, B]}}``, JSON-able.

    Raises
    ------
    ConfigError
        Different grids, wrong shapes, or no bin to compare.
    """
    a, b, w = _gather(estimate, truth)
    result: dict = {"bins": int(w.size)}
    per_channel: dict = {}
    for name, parts_of in _METRICS.items():
        parts = parts_of(a, b, w)
        result[name] = _ratio(parts, False)
        per_channel[name] = [float(v) for v in _ratio(parts, True)]
    result["per_channel"] = per_channel
    return result
