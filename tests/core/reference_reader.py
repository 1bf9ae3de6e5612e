"""An operation-for-operation scalar transcription of MERL's ``BRDFRead.cpp``, as a test oracle.

Deliberately plain Python (no numpy) so it shares no code with ``core``: ``math`` calls the C
library's ``sin``/``cos``/``acos``/``atan2``/``sqrt`` as the compiled reader does, and every
arithmetic step is the C code's, in its order, in double precision.

The reader takes angles. :func:`std_coords_to_half_diff_coords` builds the two directions from
them with ``sin``/``cos`` (:func:`direction`), forms the half vector from those vectors *as they
are* — it normalises copies of them, but sums the originals — normalises only the sum, and
rotates the normalised incident vector by Rodrigues' formula. :func:`half_diff_of_vectors` is
the same conversion started from the two vectors (what a caller of ``TabulatedBrdf.eval``
passes), so that ``half_diff_of_vectors(direction(θi, φi), direction(θo, φo))`` equals
``std_coords_to_half_diff_coords(θi, φi, θo, φo)`` bit for bit.

Where the C code is undefined — ``acos`` of a rounded cosine just outside [−1, 1] gives NaN, and
``(int)NaN`` is undefined behaviour — this follows what x86-64 does: NaN, then INT_MIN, which the
index functions clamp to bin 0.
"""

from __future__ import annotations

import math

RES_TH, RES_TD, RES_PD = 90, 90, 360

_INT_MIN = -(2**31)


def _acos(x):
    """C's ``acos``: NaN outside [−1, 1] instead of Python's ValueError."""
    return math.acos(x) if -1.0 <= x <= 1.0 else math.nan


def _int(x):
    """C's ``(int)x`` (truncation towards zero); NaN and out of range give INT_MIN as on x86-64."""
    if x != x or not -2147483649.0 < x < 2147483648.0:
        return _INT_MIN
    return int(x)


def cross_product(v1, v2):
    return [
        v1[1] * v2[2] - v1[2] * v2[1],
        v1[2] * v2[0] - v1[0] * v2[2],
        v1[0] * v2[1] - v1[1] * v2[0],
    ]


def normalize(v):
    """A normalised copy (the C code normalises in place)."""
    length = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return [v[0] / length, v[1] / length, v[2] / length]


def rotate_vector(vector, axis, angle):
    cos_ang = math.cos(angle)
    sin_ang = math.sin(angle)
    out = [vector[0] * cos_ang, vector[1] * cos_ang, vector[2] * cos_ang]
    temp = axis[0] * vector[0] + axis[1] * vector[1] + axis[2] * vector[2]
    temp = temp * (1.0 - cos_ang)
    out = [out[0] + axis[0] * temp, out[1] + axis[1] * temp, out[2] + axis[2] * temp]
    cross = cross_product(axis, vector)
    return [out[0] + cross[0] * sin_ang, out[1] + cross[1] * sin_ang, out[2] + cross[2] * sin_ang]


def direction(theta, phi):
    """The reader's vector of spherical angles: ``(sin θ cos φ, sin θ sin φ, cos θ)``."""
    z = math.cos(theta)
    proj = math.sin(theta)
    return [proj * math.cos(phi), proj * math.sin(phi), z]


def half_diff_of_vectors(in_vec, out_vec):
    """(theta_half, fi_half, theta_diff, fi_diff) of two directions, as the reader computes them.

    ``in_vec`` and ``out_vec`` play the reader's ``in_vec_*``/``out_vec_*`` variables: the half
    vector is their sum halved and normalised (not the sum of normalised copies); the difference
    vector rotates the normalised ``in``.
    """
    inv = normalize(in_vec)
    normalize(out_vec)  # the reader normalises `out` too, and then never uses it
    half = normalize(
        [
            (in_vec[0] + out_vec[0]) / 2.0,
            (in_vec[1] + out_vec[1]) / 2.0,
            (in_vec[2] + out_vec[2]) / 2.0,
        ]
    )
    theta_half = _acos(half[2])
    fi_half = math.atan2(half[1], half[0])
    bi_normal = [0.0, 1.0, 0.0]
    normal = [0.0, 0.0, 1.0]
    temp = rotate_vector(inv, normal, -fi_half)
    diff = rotate_vector(temp, bi_normal, -theta_half)
    return theta_half, fi_half, _acos(diff[2]), math.atan2(diff[1], diff[0])


def std_coords_to_half_diff_coords(theta_in, fi_in, theta_out, fi_out):
    """(theta_half, fi_half, theta_diff, fi_diff) from the two directions' spherical angles."""
    return half_diff_of_vectors(direction(theta_in, fi_in), direction(theta_out, fi_out))


def theta_half_index(theta_half):
    if theta_half <= 0.0:
        return 0
    theta_half_deg = (theta_half / (math.pi / 2.0)) * RES_TH
    temp = theta_half_deg * RES_TH
    temp = math.sqrt(temp)
    ret_val = _int(temp)
    if ret_val < 0:
        ret_val = 0
    if ret_val >= RES_TH:
        ret_val = RES_TH - 1
    return ret_val


def theta_diff_index(theta_diff):
    tmp = _int(theta_diff / (math.pi * 0.5) * RES_TD)
    if tmp < 0:
        return 0
    if tmp < RES_TD - 1:
        return tmp
    return RES_TD - 1


def phi_diff_index(phi_diff):
    # Reciprocity: the BRDF is unchanged under phi_diff -> phi_diff + pi.
    if phi_diff < 0.0:
        phi_diff += math.pi
    tmp = _int(phi_diff / math.pi * RES_PD / 2)
    if tmp < 0:
        return 0
    if tmp < RES_PD // 2 - 1:
        return tmp
    return RES_PD // 2 - 1


def _index(theta_half, theta_diff, fi_diff):
    return (
        phi_diff_index(fi_diff)
        + theta_diff_index(theta_diff) * RES_PD // 2
        + theta_half_index(theta_half) * RES_PD // 2 * RES_TD
    )


def lookup_index_angles(theta_in, fi_in, theta_out, fi_out):
    """Flat bin index (within one channel) the reader's ``lookup_brdf_val`` reads."""
    th, _, td, pd = std_coords_to_half_diff_coords(theta_in, fi_in, theta_out, fi_out)
    return _index(th, td, pd)


def lookup_index(wi, wo):
    """Flat bin index of a pair of direction vectors (:func:`half_diff_of_vectors`)."""
    th, _, td, pd = half_diff_of_vectors(list(wi), list(wo))
    return _index(th, td, pd)
