"""A line-by-line scalar transcription of MERL's ``BRDFRead.cpp``, as a test oracle.

Deliberately plain Python (no numpy) so it shares no code with ``core``.
"""

from __future__ import annotations

import math

RES_TH, RES_TD, RES_PD = 90, 90, 360


def _normalize(v):
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return [v[0] / n, v[1] / n, v[2] / n]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _rotate_vector(vector, axis, angle):
    c, s = math.cos(angle), math.sin(angle)
    out = [vector[i] * c for i in range(3)]
    temp = sum(axis[i] * vector[i] for i in range(3)) * (1.0 - c)
    out = [out[i] + axis[i] * temp for i in range(3)]
    cr = _cross(axis, vector)
    return [out[i] + cr[i] * s for i in range(3)]


def std_coords_to_half_diff_coords(wi, wo):
    """(theta_half, fi_half, theta_diff, fi_diff) from two unit vectors."""
    inv, outv = _normalize(wi), _normalize(wo)
    half = _normalize([(inv[i] + outv[i]) / 2.0 for i in range(3)])
    theta_half = math.acos(half[2])
    fi_half = math.atan2(half[1], half[0])
    temp = _rotate_vector(inv, [0.0, 0.0, 1.0], -fi_half)
    diff = _rotate_vector(temp, [0.0, 1.0, 0.0], -theta_half)
    return theta_half, fi_half, math.acos(diff[2]), math.atan2(diff[1], diff[0])


def theta_half_index(theta_half):
    if theta_half <= 0.0:
        return 0
    temp = math.sqrt((theta_half / (math.pi / 2.0)) * RES_TH * RES_TH)
    return min(max(int(temp), 0), RES_TH - 1)


def theta_diff_index(theta_diff):
    tmp = int(theta_diff / (math.pi * 0.5) * RES_TD)
    return min(max(tmp, 0), RES_TD - 1)


def phi_diff_index(phi_diff):
    if phi_diff < 0.0:
        phi_diff += math.pi
    tmp = int(phi_diff / math.pi * RES_PD / 2)
    return min(max(tmp, 0), RES_PD // 2 - 1)


def lookup_index(wi, wo):
    th, _, td, pd = std_coords_to_half_diff_coords(wi, wo)
    return (
        phi_diff_index(pd)
        + theta_diff_index(td) * RES_PD // 2
        + theta_half_index(th) * RES_PD // 2 * RES_TD
    )
