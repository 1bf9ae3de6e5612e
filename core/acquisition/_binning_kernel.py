"""Fused compiled loops for bin filling (numba): a few passes per chunk instead of ~50.

Imported lazily by :mod:`core.acquisition.binning` at the first image, and compiled at the
first call, so CLI start-up pays for neither (docs/benchmarks.md has the costs).
``cache=False``: the desktop bundle is read-only, so nothing is written next to the package.

The per-pixel math is :func:`core.acquisition._binning_numpy.mapped_chunks`' operation for
operation, in float32 on the same precomputed geometry (same clamps, same φd fold, same
``min_cos``, hidden-by-light and saturation rules), a chunk of pixels at a time:

1. :func:`prepare` (SIMD: one array a component, no branch): the dot products, d², cos θi,
   the lit test, and the arguments of the three inverse trigonometric functions;
2. numpy's own float32 ``arccos``/``arctan2`` on those (SIMD, much faster than libm's scalar
   ``atan2f``, and the very functions the numpy path calls);
3. :func:`finish`: bin indices, clamps, the plan's bin mask, ``f = L/(E·k)``, and either
   the sample arrays or the accumulators (count, Σ, Σ² per channel) directly.

:func:`scatter` adds stored samples to the accumulators
(:meth:`core.acquisition.binning.Accumulator.add`).

The dot products are summed as numpy's float32 matmul sums them with OpenBLAS on x86-64
(an FMA chain, :func:`_dot3`), so bins and values equal the numpy path's bit for bit there;
a BLAS that sums otherwise moves a pixel only within float32 rounding of a bin edge
(tests/core/test_binning.py checks both paths against each other). Accumulator sums are
added in sample order (the numpy path adds neighbouring pairs first): equal to float64
rounding.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": False, "nogil": True, "fastmath": False, "error_model": "numpy"}


@numba.njit(inline="always", **_JIT)
def _fma(a, b, c):
    """``a·b + c`` rounded once to float32 (the product of two float32 is exact in float64)."""
    return np.float32(np.float64(a) * np.float64(b) + np.float64(c))


@numba.njit(inline="always", **_JIT)
def _dot3(a0, a1, a2, b0, b1, b2):
    """A float32 dot product summed as numpy's matmul does (OpenBLAS: an FMA chain)."""
    return _fma(a2, b2, _fma(a1, b1, a0 * b0))


@numba.njit(**_JIT)
def prepare(
    n0, n1, n2,  # (k,) float32: the chunk's normals, one array a component
    w0, w1, w2,  # (k,) float32: wo
    m0, m1, m2,  # (k,) float32: m = n × wo
    cos_o,  # (k,) float32
    rco_half,  # (k,) float32: R·cos θo / 2
    lf,  # (3,) float32: L − centre
    consts,  # (4,) float32: c0 = |L|² + R², −2R, R, min_cos
    use,  # out (k,) bool: lit above min_cos (the caller removes hidden pixels)
    cd,  # out (k,) float32: cos θd
    hs,  # out: |n × (wi + wo)|
    hc,  # out: cos θi + cos θo
    gy,  # out: |wi·m|
    gx,  # out: sgn(wi·m)·cos θd·(cos θo − cos θi)
    inv_e,  # out: d²/cos θi, mm²
):  # fmt: skip
    """Trigonometric arguments of one chunk of pixels; returns how many are lit.

    One array a component and no branch, so that it compiles to SIMD: every pixel is
    computed (garbage, possibly NaN, where ``use`` is False) and :func:`finish` skips
    the unlit ones.
    """
    lx, ly, lz = lf[0], lf[1], lf[2]
    c0, m2r, rad, min_cos = consts[0], consts[1], consts[2], consts[3]
    half = np.float32(0.5)
    one = np.float32(1.0)
    hl0, hl1, hl2 = half * lx, half * ly, half * lz
    mlz, mly, mlx = -lz, -ly, -lx
    lit = 0
    for i in range(cos_o.size):
        nx, ny, nz = n0[i], n1[i], n2[i]
        a = _dot3(lx, ly, lz, nx, ny, nz)
        d2 = a * m2r + c0
        inv_d = one / np.float32(math.sqrt(d2))
        cos_i = (a - rad) * inv_d
        u = cos_i > min_cos
        use[i] = u
        lit += u
        # cos²θd = (1 + wi·wo)/2; < 0 (NaN root) only by rounding: fmin makes cos θd 1.
        bh = _dot3(hl0, hl1, hl2, w0[i], w1[i], w2[i])
        c = np.float32(math.sqrt((bh - rco_half[i]) * inv_d + half))
        c = c if c <= one else one
        # |n × (wi + wo)| = |(n × L)/d + n × wo|: no cancellation near the peak.
        mx, my, mz = m0[i], m1[i], m2[i]
        kx = _fma(mly, nz, lz * ny) * inv_d + mx
        ky = _fma(lx, nz, mlz * nx) * inv_d + my
        kz = _fma(mlx, ny, ly * nx) * inv_d + mz
        co = cos_o[i]
        # φd folded onto [0, π]: atan2(|y|, sgn(y)·x), wi·m = (L·m)/d.
        g = _dot3(lx, ly, lz, mx, my, mz) * inv_d
        cd[i] = c
        hs[i] = np.float32(math.sqrt(kx * kx + ky * ky + kz * kz))
        hc[i] = cos_i + co
        gy[i] = abs(g)
        gx[i] = (np.float32(math.copysign(one, g)) * (co - cos_i)) * c
        inv_e[i] = d2 / cos_i
    return lit


@numba.njit(**_JIT)
def finish(
    lo,  # first pixel of the chunk
    j0,  # first chunk position to do
    k,  # pixels in the chunk
    use,  # (k,) bool, from prepare
    theta_d,  # (k,) float32: arccos(cd)
    theta_h,  # (k,) float32: arctan2(hs, hc)
    phi_d,  # (k,) float32: arctan2(gy, gx)
    inv_e,  # (k,) float32
    flat,  # (N,) int64: index into the flattened image
    rows,  # (H·W, 3) float32 radiance
    keep,  # (grid.size,) bool, or (0,) to keep every bin
    scales,  # (3,) float32: k_th, k_td, k_pd (see core.acquisition._binning_numpy.safe_scale)
    inv_k,  # (3,) float32: 1/k per channel
    dims,  # (3,) int64: n_th, n_td, n_pd
    clamp,  # bool: clamp each index into its axis
    scatter,  # bool: add into count/nan/total/total_sq instead of writing out_bins/out_vals
    out_bins,  # (N,) int64
    out_vals,  # (N, 3) float32
    filled,  # samples already in out_bins/out_vals
    count,  # (grid.size,) float64
    nan,  # (3, grid.size) float64, or (3, 0) while no NaN was seen
    total,  # (3, grid.size) float64
    total_sq,  # (3, grid.size) float64
):
    """Bins and values of the lit pixels at ``[j0, k)``, written from ``filled`` on or scattered.

    Returns the new ``filled``; with ``scatter`` and an empty ``nan`` it stops at the first
    non-finite value, adds nothing of that pixel and returns ``-1 - j``: the caller
    allocates ``nan`` and calls again with ``j0 = j``.
    """
    k_th, k_td, k_pd = scales[0], scales[1], scales[2]
    n_th, n_td, n_pd = dims[0], dims[1], dims[2]
    has_keep = keep.size > 0
    for j in range(j0, k):
        if not use[j]:
            continue
        ii = np.int64(np.float32(math.sqrt(theta_h[j] * k_th)))
        it = np.int64(theta_d[j] * k_td)
        ip = np.int64(phi_d[j] * k_pd)
        if clamp:
            ii = min(ii, n_th - 1)
            it = min(it, n_td - 1)
            ip = min(ip, n_pd - 1)
        b = (ii * n_td + it) * n_pd + ip
        if has_keep and not keep[b]:
            continue
        e = inv_e[j]
        p = flat[lo + j]
        v0 = rows[p, 0] * (e * inv_k[0])
        v1 = rows[p, 1] * (e * inv_k[1])
        v2 = rows[p, 2] * (e * inv_k[2])
        if not scatter:
            out_bins[filled] = b
            out_vals[filled, 0] = v0
            out_vals[filled, 1] = v1
            out_vals[filled, 2] = v2
            filled += 1
            continue
        if nan.shape[1] == 0 and not (
            math.isfinite(v0) and math.isfinite(v1) and math.isfinite(v2)
        ):
            return -1 - j
        count[b] += 1.0
        for ch in range(3):
            v = v0 if ch == 0 else v1 if ch == 1 else v2
            if math.isfinite(v):
                vd = np.float64(v)
                total[ch, b] += vd
                total_sq[ch, b] += vd * vd
            else:
                nan[ch, b] += 1.0
        filled += 1
    return filled


@numba.njit(**_JIT)
def first_nonfinite(values, start):
    """Index of the first row of ``values`` (M, 3) from ``start`` on holding NaN/inf, or -1."""
    for i in range(start, values.shape[0]):
        if not (
            math.isfinite(values[i, 0])
            and math.isfinite(values[i, 1])
            and math.isfinite(values[i, 2])
        ):
            return i
    return -1


@numba.njit(**_JIT)
def scatter(bins, values, count, nan, total, total_sq, start, stop):
    """Add samples ``[start, stop)`` of ``(bins (M,) int64, values (M, 3) float32)``.

    ``nan`` may be empty (3, 0) when no value there is non-finite. A pass per channel:
    fewer arrays in flight than one pass touching all seven (up to 1.5× faster on a MERL grid),
    and each bin's sums still add its samples in order.
    """
    size = count.size
    for i in range(start, stop):  # no bounds checks in compiled code: numpy's error, first
        if bins[i] < 0 or bins[i] >= size:
            raise IndexError("sample bin outside the grid")
    for i in range(start, stop):
        count[bins[i]] += 1.0
    for ch in range(3):
        t, t2 = total[ch], total_sq[ch]
        for i in range(start, stop):
            v = values[i, ch]
            b = bins[i]
            if math.isfinite(v):
                vd = np.float64(v)
                t[b] += vd
                t2[b] += vd * vd
            else:
                nan[ch, b] += 1.0
