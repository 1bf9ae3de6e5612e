"""Rusinkiewicz half/diff coordinates, exactly as MERL's reference reader converts them.

Directions are unit vectors in the local shading frame (z = surface normal).
The arithmetic follows ``BRDFRead.cpp`` operation for operation (Rodrigues'
rotation included), with two departures: cosines are clipped to [-1, 1] before
``acos``, so rounding never turns a direction into NaN, and numpy's vectorised
``cos``/``acos``/``atan2`` may differ from the C library's by an ulp — which moves a
lookup to the neighbouring bin only for inputs within a few ulps of a bin edge.
"""

from __future__ import annotations

import numpy as np


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _rotate_z(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate vectors (N, 3) about z by ``angle`` (N,): Rodrigues' formula for that axis."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    # z·c + z·(1 − c), not z: the reference's general formula rounds this way.
    return np.stack([x * c - y * s, x * s + y * c, z * c + z * (1.0 - c)], axis=-1)


def _rotate_y(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate vectors (N, 3) about y by ``angle`` (N,)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    return np.stack([x * c + z * s, y * c + y * (1.0 - c), z * c - x * s], axis=-1)


def half_diff(
    wi: np.ndarray, wo: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Convert direction pairs to half/diff angles.

    Parameters
    ----------
    wi, wo : ndarray, shape (N, 3) or (3,)
        Incident and outgoing directions, local frame, need not be normalised.

    Returns
    -------
    theta_h, phi_h, theta_d, phi_d : ndarray, shape (N,)
        Radians. θh, θd ∈ [0, π]; φh, φd ∈ (-π, π] (``atan2``).
    """
    wi = _unit(np.atleast_2d(np.asarray(wi, dtype=np.float64)))
    wo = _unit(np.atleast_2d(np.asarray(wo, dtype=np.float64)))
    h = _unit(wi + wo)
    theta_h = np.arccos(np.clip(h[:, 2], -1.0, 1.0))
    phi_h = np.arctan2(h[:, 1], h[:, 0])
    d = _rotate_y(_rotate_z(wi, -phi_h), -theta_h)
    theta_d = np.arccos(np.clip(d[:, 2], -1.0, 1.0))
    phi_d = np.arctan2(d[:, 1], d[:, 0])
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
    wi = _rotate_z(_rotate_y(d, th), ph)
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
