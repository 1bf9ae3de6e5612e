"""Directional albedo ``a(θi) = ∫ f(wi, wo) cos θo dωo`` by deterministic quadrature.

The integral is taken over the half vector h rather than over wo, because every peaked
lobe in these models (specular, Ward, Phong-like) is a narrow function of θh:
``dωo = 4 (wi·h) dωh``. For each φh the θh range is cut exactly where wo reaches the
horizon, ``tan 2θh = -cos θi / (sin θi cos φh)``, so the integrand is smooth on the
domain and Gauss-Legendre converges fast; ``θh = θmax · u³`` crowds nodes towards the
normal, where the narrow lobes live. The integrand is even in φh (isotropy, wi in the
xz-plane), so φh runs over [0, π] and counts twice.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from core.materials.models.base import Material

BrdfFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


def directional_albedo(
    material: Material | BrdfFunction, theta_i: float, *, n: int = 96
) -> np.ndarray:
    """Fraction of light from ``theta_i`` reflected into the hemisphere, per channel.

    Parameters
    ----------
    material : Material or callable
        A material, or any ``fn(wi, wo) -> (N, 3)`` in 1/sr (a tabulated BRDF's ``eval``).
    theta_i : float
        Incidence angle from the normal, radians; 0 at or beyond π/2.
    n : int, keyword-only
        Gauss-Legendre nodes per dimension (n² evaluations).

    Returns
    -------
    ndarray, shape (3,)
        Dimensionless albedo (RGB); <= 1 for an energy-conserving BRDF.
    """
    fn = material.eval if isinstance(material, Material) else material
    if not 0.0 <= theta_i < np.pi / 2:
        return np.zeros(3)
    x, w = np.polynomial.legendre.leggauss(int(n))
    u, wu = 0.5 * (x + 1.0), 0.5 * w
    phi, wphi = 0.5 * np.pi * (x + 1.0), 0.5 * np.pi * w
    ci, si = np.cos(theta_i), np.sin(theta_i)
    t_max = 0.5 * np.arctan2(ci, -si * np.cos(phi))  # (n,) per φh: wo on the horizon
    theta = t_max[:, None] * u[None, :] ** 3
    d_theta = t_max[:, None] * 3.0 * u[None, :] ** 2 * wu[None, :]
    st, ct = np.sin(theta).ravel(), np.cos(theta).ravel()
    cp = np.repeat(np.cos(phi), n)
    sp = np.repeat(np.sin(phi), n)
    h = np.stack([st * cp, st * sp, ct], axis=1)
    wi = np.broadcast_to([si, 0.0, ci], h.shape)
    wi_h = h @ np.array([si, 0.0, ci])
    wo = 2.0 * wi_h[:, None] * h - wi
    weight = 2.0 * np.repeat(wphi, n) * d_theta.ravel() * st * 4.0 * wi_h * wo[:, 2]
    f = np.asarray(fn(np.ascontiguousarray(wi), wo), dtype=np.float64)
    return weight @ f
