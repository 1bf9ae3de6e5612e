"""Rusinkiewicz half/diff coordinates, exactly as MERL's reference reader converts them.

Directions are unit vectors in the local shading frame (z = surface normal).
:func:`half_diff` follows ``std_coords_to_half_diff_coords`` in ``BRDFRead.cpp`` operation for
operation: the half vector is the sum of the two directions *as given*, halved and normalised
(the inputs themselves are not normalised again first: the reader builds its vectors with
sin/cos and sums those, so a port that normalises them before summing rounds differently and
lands in the neighbouring bin at exact bin edges — in-plane pairs, mirror pairs, whole-degree
angles); the difference vector is the normalised incident direction turned by Rodrigues'
rotation, the general formula's terms in its order. Departures: cosines are clipped to
[-1, 1] before ``acos`` (where the reader's ``acos`` gives NaN, which its index functions send
to bin 0, as the clip's 0 does), directions whose length is not 1 to within ``UNIT_TOLERANCE``
are normalised first (so that their half vector still bisects them), and numpy's vectorised
``acos``/``atan2`` may differ from the C library's by an ulp (numpy's AVX-512 versions do) —
which moves a lookup to the neighbouring bin only where an angle falls within an ulp of a bin
edge. ``half_diff(..., libm=True)`` uses the C library's functions (slowly, element by element)
and is then the reader's bit for bit; ``core.grid.Grid.lookup_index`` does that for the pairs
near a bin edge, so lookups are the reader's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

#: Directions whose squared length is 1 to within this are used as given (see the module notes).
UNIT_TOLERANCE = 1e-6


def _normalize(v: np.ndarray) -> np.ndarray:
    """``v / sqrt(x·x + y·y + z·z)`` per row, in the reference's order of operations."""
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    length = np.sqrt(x * x + y * y + z * z)
    return np.stack([x / length, y / length, z / length], axis=-1)


def _as_directions(v: np.ndarray) -> np.ndarray:
    """(N, 3) float64: rows not unit to within ``UNIT_TOLERANCE`` normalised, others as given."""
    v = np.atleast_2d(np.asarray(v, dtype=np.float64))
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    off = ~(np.abs(x * x + y * y + z * z - 1.0) <= UNIT_TOLERANCE)
    if off.any():
        v = v.copy()
        v[off] = _normalize(v[off])
    return v


class _Trig(NamedTuple):
    cos: Callable[[np.ndarray], np.ndarray]
    sin: Callable[[np.ndarray], np.ndarray]
    acos: Callable[[np.ndarray], np.ndarray]
    atan2: Callable[[np.ndarray, np.ndarray], np.ndarray]


def _elementwise(fn: Callable[..., float], nin: int) -> Callable[..., np.ndarray]:
    """A ``math`` function (the C library's) applied element by element, float64 out."""
    ufunc = np.frompyfunc(fn, nin, 1)
    return lambda *args: np.asarray(ufunc(*args), dtype=np.float64).reshape(np.shape(args[0]))


_NUMPY = _Trig(np.cos, np.sin, np.arccos, np.arctan2)
_LIBM = _Trig(
    _elementwise(math.cos, 1),
    _elementwise(math.sin, 1),
    _elementwise(math.acos, 1),
    _elementwise(math.atan2, 2),
)


def _rotate(
    v: np.ndarray, axis: tuple[float, float, float], c: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """Rotate vectors (N, 3) about a unit ``axis`` by the angle of cosine ``c`` and sine ``s``
    (N,): the reference's ``rotate_vector``, Rodrigues' formula term by term.

    The terms with a zero axis component are kept: they change no value but the sign of a zero
    (``v·c + 0·temp``), and that sign decides ``atan2(±0, x < 0) = ±π``, bin 0 or the last φd bin.
    """
    a0, a1, a2 = axis
    v0, v1, v2 = v[:, 0], v[:, 1], v[:, 2]
    temp = (a0 * v0 + a1 * v1 + a2 * v2) * (1.0 - c)
    cross = (a1 * v2 - a2 * v1, a2 * v0 - a0 * v2, a0 * v1 - a1 * v0)
    out = [
        (v0 * c + a0 * temp) + cross[0] * s,
        (v1 * c + a1 * temp) + cross[1] * s,
        (v2 * c + a2 * temp) + cross[2] * s,
    ]
    return np.stack(out, axis=-1)


_Z = (0.0, 0.0, 1.0)  # the reader's `normal`
_Y = (0.0, 1.0, 0.0)  # the reader's `bi_normal`


def half_diff(
    wi: np.ndarray, wo: np.ndarray, *, libm: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Convert direction pairs to half/diff angles, as the reference reader does.

    Parameters
    ----------
    wi, wo : ndarray, shape (N, 3) or (3,)
        Incident and outgoing unit directions, local frame. They are summed as given, like the
        reader's vectors; a direction whose length is not 1 (to within ``UNIT_TOLERANCE`` in
        its square) is normalised first.
    libm : bool, keyword-only
        Take every trigonometric function from the C library (Python's ``math``, element by
        element, a few µs a pair) instead of numpy: then the angles are the compiled reader's bit
        for bit (on the same C library). ``core.grid.Grid.lookup_index`` uses it for the few
        pairs within rounding of a bin edge.

    Returns
    -------
    theta_h, phi_h, theta_d, phi_d : ndarray, shape (N,)
        Radians. θh, θd ∈ [0, π]; φh, φd ∈ (-π, π] (``atan2``).
    """
    trig = _LIBM if libm else _NUMPY
    wi = _as_directions(wi)
    wo = _as_directions(wo)
    # The reader: half = normalize((in_vec + out_vec) / 2) of the vectors as built, not of
    # normalised copies; the rotation turns the normalised `in`.
    h = _normalize((wi + wo) / 2.0)
    theta_h = trig.acos(np.clip(h[:, 2], -1.0, 1.0))
    phi_h = trig.atan2(h[:, 1], h[:, 0])
    temp = _rotate(_normalize(wi), _Z, trig.cos(-phi_h), trig.sin(-phi_h))
    d = _rotate(temp, _Y, trig.cos(-theta_h), trig.sin(-theta_h))
    theta_d = trig.acos(np.clip(d[:, 2], -1.0, 1.0))
    phi_d = trig.atan2(d[:, 1], d[:, 0])
    return theta_h, phi_h, theta_d, phi_d


def from_half_diff(
    theta_h: np.ndarray,
    theta_d: np.ndarray,
    phi_d: np.ndarray,
    phi_h: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Convert half/diff angles to direction pairs; inverse of :func:`half_diff`.

    Parameters
    ----------
    theta_h, theta_d, phi_d : array_like, broadcastable
        Radians.
    phi_h : array_like or float, optional
        Azimuth of the half vector, radians; irrelevant for isotropic BRDFs.

    Returns
    -------
    wi, wo : ndarray, shape (N, 3)
        Unit directions, N the broadcast size of the inputs (flattened).
    """
    th, td, pd, ph = (
        np.ravel(a).astype(np.float64) for a in np.broadcast_arrays(theta_h, theta_d, phi_d, phi_h)
    )
    st = np.sin(td)
    d = np.stack([st * np.cos(pd), st * np.sin(pd), np.cos(td)], axis=-1)
    wi = _rotate(_rotate(d, _Y, np.cos(th), np.sin(th)), _Z, np.cos(ph), np.sin(ph))
    h = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    return wi, wo


def cosines(
    theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """cos θi and cos θo from half/diff angles (broadcasting), as in docs/reference-facts.md.

    ``wi.z = cos θd cos θh − sin θd cos φd sin θh`` and ``wo.z`` with a plus.
    """
    a = np.cos(theta_d) * np.cos(theta_h)
    b = np.sin(theta_d) * np.cos(phi_d) * np.sin(theta_h)
    return a - b, a + b
