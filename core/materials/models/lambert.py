"""Diffuse reflectors: Lambert and Oren-Nayar."""

from __future__ import annotations

import numpy as np

from core.materials.models.base import Material
from core.materials.models.params import choice, jsonable, rgb, scalar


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


ON_VARIANTS = ("qualitative", "fujii")


class OrenNayar(Material):
    """Oren-Nayar rough diffuse reflector; ``sigma = 0`` is Lambert in both variants.

    ``qualitative`` (Oren & Nayar 1994), σ the facet-slope deviation in radians:
    ``f = ρ/π · (A + B · max(0, cos(φi - φo)) · sin α · tan β)``, α = max(θi, θo),
    β = min(θi, θo), ``A = 1 - σ²/(2(σ² + 0.33))``, ``B = 0.45 σ²/(σ² + 0.09)``.
    Its albedo exceeds ρ by up to ~0.8 % near grazing incidence (the approximation drops
    the interreflection term unevenly), so it is not strictly energy-conserving at ρ = 1.

    ``fujii`` (Fujii 2012, "a tiny improvement of Oren-Nayar"), σ a roughness in [0, 1]:
    ``f = ρ · (A + B s/t)``, ``s = wi·wo - cos θi cos θo``, ``t = max(cos θi, cos θo)``
    where s > 0 else 1, ``A = 1/(π + (π/2 - 2/3)σ)``, ``B = σA``; albedo <= ρ.

    Parameters
    ----------
    albedo : float or 3 floats, keyword-only
        ρ in [0, 1], per channel.
    sigma : float, keyword-only
        Roughness in [0, 1] (radians for ``qualitative``).
    variant : {"qualitative", "fujii"}, keyword-only
    name : str, keyword-only
    """

    model = "oren-nayar"

    def __init__(
        self,
        *,
        albedo: object = 0.8,
        sigma: float = 0.3,
        variant: str = "qualitative",
        name: str = "",
    ) -> None:
        super().__init__(name)
        self.albedo = rgb(albedo, "albedo", hi=1.0)
        self.sigma = scalar(sigma, "sigma", lo=0.0, hi=1.0)
        self.variant = choice(variant, "variant", ON_VARIANTS)

    def _eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        # s = cos(φi-φo)·sin θi·sin θo, and sin α·tan β = sin θi sin θo / max(cos θi, cos θo):
        # both forms need no angles, so no 0/0 at the normal.
        s = np.sum(wi[:, :2] * wo[:, :2], axis=1)
        t = np.maximum(wi[:, 2], wo[:, 2])
        if self.variant == "qualitative":
            s2 = self.sigma**2
            a = 1.0 - 0.5 * s2 / (s2 + 0.33)
            b = 0.45 * s2 / (s2 + 0.09)
            term = (a + b * np.maximum(s, 0.0) / t) / np.pi
        else:
            a = 1.0 / (np.pi + (np.pi / 2 - 2.0 / 3.0) * self.sigma)
            term = a + self.sigma * a * s / np.where(s > 0.0, t, 1.0)
        return self.albedo * term[:, None]

    def params(self) -> dict:
        return {"albedo": jsonable(self.albedo), "sigma": self.sigma, "variant": self.variant}
