"""The HDR merge and the 2×2 binning in one compiled pass (numba).

Imported lazily by :mod:`core.acquisition.hdr` (:func:`core.compiled.kernel`) at the first
bracket. :func:`merge_bin` is :func:`core.acquisition.hdr.merge_bracket` followed by
:func:`core.acquisition.hdr.bin_rgb`, operation for operation, a photosite at a time with the
bracket's samples in registers: numpy's path makes ~12 full-image passes per frame and
iteration, float64 temporaries included; this makes one pass over the frames per photosite.

Same arithmetic as the numpy path under NumPy 2's promotion rules, so the result is bit for bit
the same: the first pass weighs in float32 (the frames' signal is float32 and the noise
constants are Python floats, which do not widen it), the re-weightings in float64 (the estimate
is float64), ``s/t`` is float32 throughout, and the sums are float64 in frame order; the estimate
is rounded to float32 before binning, and green is ``0.5·(g₁ + g₂)`` in float32.
tests/core/test_hdr.py checks both paths against each other.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": False, "nogil": True, "fastmath": False, "error_model": "numpy"}


@numba.njit(inline="always", **_JIT)
def _site(signals, y, x, times, times32, tt32, g32, r2_32, g, r2, sat, iterations, st, ok):
    """The merged radiance of photosite (y, x), float32 (NaN when every frame saturates).

    ``st`` and ``ok`` (F,) are scratch: each frame's ``s/t`` (float32) and ``s < sat``.
    """
    n = signals.shape[0]
    num = 0.0
    den = 0.0
    for f in range(n):  # first pass: weights from the samples themselves, in float32
        s = signals[f, y, x]
        st[f] = s / times32[f]
        ok[f] = s < sat
        e = s if s > 0 else np.float32(0.0)
        w = tt32[f] / (g32 * e + r2_32)
        if ok[f]:
            num += np.float64(w * st[f])
            den += np.float64(w)
    est = num / den if den > 0 else math.nan
    for _ in range(iterations):  # re-weightings with the estimate, in float64
        num = 0.0
        den = 0.0
        for f in range(n):
            if not ok[f]:
                continue
            t = times[f]
            e = est * t
            if not e > 0.0:  # np.maximum(e, 0) keeps NaN
                e = e if math.isnan(e) else 0.0
            w = (t * t) / (g * e + r2)
            num += w * np.float64(st[f])
            den += w
        est = num / den if den > 0 else math.nan
    return np.float32(est)


@numba.njit(**_JIT)
def merge_bin(signals, times, g, r2, sat, iterations, sites, out):
    """Merge a bracket per photosite and bin it 2×2 into RGB.

    Parameters
    ----------
    signals : (F, H, W) float32
        The frames' linear signal.
    times : (F,) float64
        Exposure times, seconds.
    g, r2 : float
        Shot-noise variance per unit signal and read-noise variance (NoiseModel).
    sat : float32
        Samples at or above it are left out.
    iterations : int
        Re-weightings after the first pass.
    sites : (4,) int64
        Position in the 2×2 block (0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right) of
        red, the first green, the second green and blue.
    out : (H // 2, W // 2, 3) float32
    """
    n = signals.shape[0]
    times32 = np.empty(n, dtype=np.float32)
    tt32 = np.empty(n, dtype=np.float32)
    for f in range(n):
        times32[f] = np.float32(times[f])
        tt32[f] = np.float32(times[f] * times[f])
    st = np.empty(n, dtype=np.float32)
    ok = np.empty(n, dtype=np.bool_)
    g32 = np.float32(g)
    r2_32 = np.float32(r2)
    half = np.float32(0.5)
    h2, w2 = out.shape[0], out.shape[1]
    dy = np.empty(4, dtype=np.int64)
    dx = np.empty(4, dtype=np.int64)
    for k in range(4):
        dy[k] = sites[k] // 2
        dx[k] = sites[k] % 2
    for r in range(h2):
        for c in range(w2):
            y, x = 2 * r, 2 * c
            red = _site(signals, y + dy[0], x + dx[0], times, times32, tt32, g32, r2_32, g, r2,
                        sat, iterations, st, ok)  # fmt: skip
            g1 = _site(signals, y + dy[1], x + dx[1], times, times32, tt32, g32, r2_32, g, r2,
                       sat, iterations, st, ok)  # fmt: skip
            g2 = _site(signals, y + dy[2], x + dx[2], times, times32, tt32, g32, r2_32, g, r2,
                       sat, iterations, st, ok)  # fmt: skip
            blue = _site(signals, y + dy[3], x + dx[3], times, times32, tt32, g32, r2_32, g, r2,
                         sat, iterations, st, ok)  # fmt: skip
            out[r, c, 0] = red
            out[r, c, 1] = half * (g1 + g2)
            out[r, c, 2] = blue
