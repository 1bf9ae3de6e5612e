"""Compiled combination of corpus tables and their squares (numba), one pass over the corpus.

f_o[j] = Σₜ W1[o, t]·A[t, j] + W2[o, t]·A[t, j]², for
:func:`core.reconstruction.lincomb_fit.combine_tables`
with the ``tables-squared`` atoms. The numpy path squares each chunk into a temporary and
makes two matrix products (~0.9 s at MERL size); this reads each value once, in blocks of
columns spread over the cores. Sums are float64, so it agrees with the numpy path (float32
products) to float32 rounding. Loaded through :func:`core.compiled.kernel`; ``cache=False``
because the desktop bundle is read-only.
"""

from __future__ import annotations

import numba
import numpy as np

#: Columns a block: 3 float64 accumulators of this many stay in the L1/L2 cache.
BLOCK = 2048


@numba.njit(parallel=True, cache=False, nogil=True)
def combine_squares(flat, W1, W2, out):  # pragma: no cover - compiled
    """out (3, n) float32 ← W1 · flat + W2 · flat² for flat (p, n) float32, W1, W2 (3, p)."""
    p, n = flat.shape
    for k in numba.prange((n + BLOCK - 1) // BLOCK):
        s = k * BLOCK
        e = min(n, s + BLOCK)
        acc = np.zeros((3, e - s))
        for t in range(p):
            a0, a1, a2 = W1[0, t], W1[1, t], W1[2, t]
            b0, b1, b2 = W2[0, t], W2[1, t], W2[2, t]
            for j in range(s, e):
                v = np.float64(flat[t, j])
                v2 = v * v
                acc[0, j - s] += a0 * v + b0 * v2
                acc[1, j - s] += a1 * v + b1 * v2
                acc[2, j - s] += a2 * v + b2 * v2
        for j in range(s, e):
            out[0, j] = acc[0, j - s]
            out[1, j] = acc[1, j - s]
            out[2, j] = acc[2, j - s]
