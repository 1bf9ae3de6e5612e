"""Orthonormal 3-D Haar transform, non-standard decomposition, in Mallat layout.

The non-standard (pyramid) decomposition applies one Haar step along each of the
three axes, then recurses on the low-pass octant only. Coefficients stay in one
cube the size of the input: after ``L`` levels the scaling coefficients occupy
``[0:n/2^L]³`` and the 7 detail sub-bands of level ``k`` (1 = finest) occupy the
rest of ``[0:n/2^(k-1)]³``. A flat index into that cube names a coefficient, which
is how the Common Wavelet Basis is stored.

Written here rather than through ``pywt.wavedecn`` because it is ~10x faster on
256³ float32 and the single-cube layout makes coefficient sets plain index arrays.
"""

from __future__ import annotations

import numpy as np

_S = np.float32(1.0 / np.sqrt(2.0))


def _step(block: np.ndarray, axis: int) -> None:
    """One orthonormal Haar step along ``axis`` of ``block``, in place: lows first, then highs."""
    view = np.moveaxis(block, axis, 0)
    even, odd = view[0::2].copy(), view[1::2].copy()
    half = even.shape[0]
    np.add(even, odd, out=view[:half])
    np.subtract(even, odd, out=view[half:])
    view *= _S


def _unstep(block: np.ndarray, axis: int) -> None:
    """Inverse of :func:`_step`, in place."""
    view = np.moveaxis(block, axis, 0)
    half = view.shape[0] // 2
    lo, hi = view[:half].copy(), view[half:].copy()
    np.add(lo, hi, out=view[0::2])
    np.subtract(lo, hi, out=view[1::2])
    view *= _S


def max_levels(n: int) -> int:
    """Number of levels a cube of side ``n`` (a power of two) allows."""
    if n < 1 or n & (n - 1):
        raise ValueError(f"cube side must be a power of two, got {n}")
    return n.bit_length() - 1


def haar3(x: np.ndarray, *, levels: int | None = None) -> np.ndarray:
    """Forward transform.

    Parameters
    ----------
    x : ndarray, shape (n, n, n)
        n a power of two.
    levels : int, optional, keyword-only
        Decomposition depth, ``log2(n)`` (all the way) by default.

    Returns
    -------
    ndarray, shape (n, n, n), float32
        Coefficients in Mallat layout (module notes). The transform is orthonormal:
        the sum of squares is preserved.
    """
    c = np.array(x, dtype=np.float32, copy=True)
    n = _cube_side(c)
    levels = max_levels(n) if levels is None else levels
    size = n
    for _ in range(levels):
        block = c[:size, :size, :size]
        for axis in range(3):
            _step(block, axis)
        size //= 2
    return c


def ihaar3(c: np.ndarray, *, levels: int | None = None) -> np.ndarray:
    """Inverse of :func:`haar3`; ``c`` (n, n, n) → values (n, n, n) float32."""
    x = np.array(c, dtype=np.float32, copy=True)
    n = _cube_side(x)
    levels = max_levels(n) if levels is None else levels
    size = n >> (levels - 1) if levels else n
    for _ in range(levels):
        block = x[:size, :size, :size]
        for axis in (2, 1, 0):
            _unstep(block, axis)
        size *= 2
    return x


def coefficient_level(flat: np.ndarray, n: int) -> np.ndarray:
    """Level of coefficients given by flat Mallat index in a cube of side ``n``.

    Returns
    -------
    ndarray of int
        −1 for the scaling coefficient at the origin; otherwise ``ℓ = floor(log2(max(i, j, k)))``,
        numbered from the coarsest (ℓ = 0 has 7 coefficients, ℓ has 7·8^ℓ), so the paper's
        "levels 0, 1, 2" are ℓ ≤ 2. Details of level ℓ have support boxes of side ``n / 2^ℓ``.
    """
    i, j, k = np.unravel_index(np.asarray(flat), (n, n, n))
    m = np.maximum(np.maximum(i, j), k)
    return np.where(m == 0, -1, np.floor(np.log2(np.maximum(m, 1))).astype(int))


def _cube_side(a: np.ndarray) -> int:
    if a.ndim != 3 or len(set(a.shape)) != 1:
        raise ValueError(f"expected a cube (n, n, n), got shape {a.shape}")
    return a.shape[0]
