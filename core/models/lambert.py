"""Diffuse reflectors: Lambert and Oren-Nayar."""

from __future__ import annotations

import numpy as np

from .base import Material
from .params import jsonable, rgb, scalar


class Lambert(Material):
    """Ideal diffuse reflector, ``f = ρ/π``.

    Parameters
    ----------
    albedo : float or 3 floats, keyword-only
        Directional-hemispherical reflectance ρ in [0, 1], per channel.
    name : str, keyword-only
    """

    model = "lambert"

    def __init__(self, *, albedo: object = 0.8, name: str = "") -> None:
        super().__init__(name)
        self.albedo = rgb(albedo, "albedo", hi=1.0)

    def _eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.albedo / np.pi, (wi.shape[0], 3)).copy()

    def params(self) -> dict:
        return {"albedo": jsonable(self.albedo)}


class OrenNayar(Material):
    """Oren-Nayar (1994) rough diffuse reflector, the qualitative model.

    ``f = ρ/π · (A + B · max(0, cos(φi - φo)) · sin α · tan β)`` with α = max(θi, θo),
    β = min(θi, θo), ``A = 1 - σ²/(2(σ² + 0.33))``, ``B = 0.45 σ²/(σ² + 0.09)``.
    ``σ = 0`` is Lambert. Reciprocal by construction.

    Parameters
    ----------
    albedo : float or 3 floats, keyword-only
        ρ in [0, 1], per channel.
    sigma : float, keyword-only
        Standard deviation of the facet slope angle, radians, in [0, π/4].
    name : str, keyword-only
    """

    model = "oren-nayar"

    def __init__(self, *, albedo: object = 0.8, sigma: float = 0.3, name: str = "") -> None:
        super().__init__(name)
        self.albedo = rgb(albedo, "albedo", hi=1.0)
        self.sigma = scalar(sigma, "sigma", lo=0.0, hi=np.pi / 4)

    def _eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        s2 = self.sigma**2
        a = 1.0 - 0.5 * s2 / (s2 + 0.33)
        b = 0.45 * s2 / (s2 + 0.09)
        # cos(φi-φo)·sin α·tan β = (wi_xy·wo_xy) / max(cos θi, cos θo): no angles, no 0/0.
        xy = np.maximum(np.sum(wi[:, :2] * wo[:, :2], axis=1), 0.0)
        term = a + b * xy / np.maximum(wi[:, 2], wo[:, 2])
        return self.albedo / np.pi * term[:, None]

    def params(self) -> dict:
        return {"albedo": jsonable(self.albedo), "sigma": self.sigma}
