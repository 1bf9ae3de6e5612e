"""Pull-push scattered-data interpolation on the 3-D BRDF grid (Gortler et al. 1996).

Pull: build a pyramid by filtering weighted values and weights down by two in each
axis; push: from the coarsest level up, fill each level with the upsampled coarser
one where its confidence is below one, blending by confidence. φd is periodic
(reciprocity), θh and θd are not.

Two refinements over the plain scheme (both measured on the CWB plan's ~72k samples
of four MERL materials, relative RMS in f):

* Non-periodic axes are upsampled with *linear extrapolation* at their ends instead
  of clamping, so a steep rise toward the θd horizon (Fresnel) is continued rather
  than flattened.
* *Residual passes*: a smooth prior is built by a pull-push whose finest level
  ignores its own samples (a non-interpolating, blurred fit); the residual of the
  samples against it is pull-pushed again and added back. Repeating this a few
  times (iterated "twicing") removes most of the blur bias of the box pyramid at
  peaks and edges. Measured cells still keep their values exactly.
"""

from __future__ import annotations

import numpy as np


def _pad_even(a: np.ndarray) -> np.ndarray:
    pad = [(0, s % 2) for s in a.shape]
    return np.pad(a, pad) if any(p[1] for p in pad) else a


def _down(a: np.ndarray) -> np.ndarray:
    """Sum over 2×2×2 blocks (a zero-padded to even sizes)."""
    a = _pad_even(a)
    n0, n1, n2 = (s // 2 for s in a.shape)
    return a.reshape(n0, 2, n1, 2, n2, 2).sum(axis=(1, 3, 5))


def _up_linear(
    a: np.ndarray, axis: int, n: int, periodic: bool, extrapolate: bool = False
) -> np.ndarray:
    """Linear upsampling by two along ``axis`` to length ``n`` (cell-centred samples).

    Non-periodic ends are clamped, or linearly extrapolated with ``extrapolate``.
    """
    a = np.moveaxis(a, axis, 0)
    m = a.shape[0]
    # Fine cell i has centre (i + 0.5)/2 - 0.5 in coarse cell-centre coordinates.
    x = (np.arange(n) + 0.5) / 2.0 - 0.5
    i0 = np.floor(x).astype(np.intp)
    if not periodic and extrapolate and m >= 2:
        i0 = np.clip(i0, 0, m - 2)
    t = (x - i0).reshape(-1, *([1] * (a.ndim - 1)))
    if periodic:
        lo, hi = a[i0 % m], a[(i0 + 1) % m]
    else:
        lo, hi = a[np.clip(i0, 0, m - 1)], a[np.clip(i0 + 1, 0, m - 1)]
    return np.moveaxis(lo * (1 - t) + hi * t, 0, axis)


def _up(
    a: np.ndarray, shape: tuple[int, ...], periodic: tuple[bool, ...], extrapolate: bool = False
) -> np.ndarray:
    for axis, (n, wrap) in enumerate(zip(shape, periodic, strict=True)):
        a = _up_linear(a, axis, n, wrap, extrapolate)
    return a


def _pyramid(
    v: np.ndarray,
    w: np.ndarray,
    periodic: tuple[bool, ...],
    min_size: int,
    extrapolate: bool,
    interpolate: bool,
) -> np.ndarray:
    """One pull-push of ``v`` (channels, n0, n1, n2) with weights ``w``.

    With ``interpolate`` false the finest level's own samples are left out of the
    push: the result is the upsampled coarser level, a smooth fit of the samples.
    """
    levels_v, levels_w = [np.where(w > 0, v, 0.0)], [np.minimum(w, 1.0)]
    w_raw = w
    wv = levels_v[0] * w_raw
    # Pull: accumulate raw weights so the coarse value is the weighted mean of its samples.
    while min(levels_w[-1].shape) >= 2 * min_size and max(levels_w[-1].shape) > 1:
        w_sum = _down(w_raw)
        wv = np.stack([_down(c) for c in wv])
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(w_sum > 0, wv / w_sum, 0.0)
        levels_v.append(mean)
        levels_w.append(np.minimum(w_sum, 1.0))
        w_raw = np.minimum(w_sum, 1.0)
        wv = mean * w_raw
    # Push: blend each level with the upsampled coarser one by its confidence.
    filled = levels_v[-1]
    for k in range(len(levels_v) - 2, -1, -1):
        lv, lw = levels_v[k], levels_w[k]
        coarse = np.stack([_up(c, lw.shape, periodic, extrapolate) for c in filled])
        filled = coarse if (k == 0 and not interpolate) else lw * lv + (1.0 - lw) * coarse
    return filled


def pull_push(
    values: np.ndarray,
    weights: np.ndarray,
    *,
    periodic: tuple[bool, bool, bool] = (False, False, True),
    min_size: int = 1,
    extrapolate: bool = True,
    passes: int = 4,
) -> np.ndarray:
    """Fill a sparsely sampled 3-D grid.

    Parameters
    ----------
    values : ndarray, shape (..., n0, n1, n2)
        Sample values; anything where ``weights`` is 0. Leading axes (channels) are
        filled independently with the same weights.
    weights : ndarray, shape (n0, n1, n2)
        Confidence of each cell, ≥ 0 (1 for a measured bin; fractional for uncertain
        ones). Clamped to 1 at each level, as Gortler et al. do.
    periodic : tuple of bool, keyword-only
        Which axes wrap (φd does).
    min_size : int, keyword-only
        Stop pulling when an axis would get shorter than this.
    extrapolate : bool, keyword-only
        Linearly extrapolate at the ends of non-periodic axes when upsampling
        (default); False clamps (constant continuation).
    passes : int, keyword-only
        Residual passes against a smooth prior (see the module docstring); 0 is the
        plain single pull-push. Each pass costs about one pull-push.

    Returns
    -------
    ndarray, same shape as ``values``
        Measured cells keep their values where their weight is 1.
    """
    v = np.asarray(values, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if passes < 0:
        raise ValueError(f"passes must be ≥ 0, got {passes}")
    lead = v.shape[:-3]
    v = np.where(w > 0, v.reshape(-1, *w.shape), 0.0)
    prior = np.zeros_like(v)
    for _ in range(passes):
        prior += _pyramid(
            np.where(w > 0, v - prior, 0.0), w, periodic, min_size, extrapolate, False
        )
    out = prior + _pyramid(
        np.where(w > 0, v - prior, 0.0), w, periodic, min_size, extrapolate, True
    )
    out = np.where(w >= 1, v, out)
    return out.reshape(*lead, *w.shape)
