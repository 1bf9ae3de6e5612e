"""Lafortune et al. (1997) generalised cosine lobe over a Lambertian base."""

from __future__ import annotations

import numpy as np

from core.materials.models.base import Material
from core.materials.models.params import jsonable, rgb, scalar


class Lafortune(Material):
    """One generalised cosine lobe, isotropic (C_x = C_y).

    ``f = ρd/π + ρ · (n + 2)/(2π) · max(0, Cx (ix ox + iy oy) + Cz iz oz)^n``

    ``Cx = -1, Cz = 1`` is a Phong lobe about the mirror direction, ``Cx = Cz = 1`` a
    retro-reflective lobe, ``-Cx > Cz`` an off-specular lobe that rises towards grazing.
    The factor (n + 2)/(2π) makes a unit-``C`` lobe reflect at most ρ, and ``|Cx|, |Cz| <= 1``
    keeps it so; several lobes are a :class:`core.materials.models.mixture.Mixture`.

    Parameters
    ----------
    diffuse : float or 3 floats, keyword-only
        Lambertian albedo ρd in [0, 1].
    rho : float or 3 floats, keyword-only
        Lobe reflectance ρ in [0, 1].
    cx, cz : float, keyword-only
        Lobe coefficients, each in [-1, 1].
    exponent : float, keyword-only
        Lobe exponent n in [0, 100000].
    name : str, keyword-only
    """

    model = "lafortune"

    def __init__(
        self,
        *,
        diffuse: object = 0.3,
        rho: object = 0.5,
        cx: float = -1.0,
        cz: float = 1.0,
        exponent: float = 30.0,
        name: str = "",
    ) -> None:
        super().__init__(name)
        self.diffuse = rgb(diffuse, "diffuse", hi=1.0)
        self.rho = rgb(rho, "rho", hi=1.0)
        self.cx = scalar(cx, "cx", lo=-1.0, hi=1.0)
        self.cz = scalar(cz, "cz", lo=-1.0, hi=1.0)
        self.exponent = scalar(exponent, "exponent", lo=0.0, hi=1e5)

    def _eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        dot = self.cx * np.sum(wi[:, :2] * wo[:, :2], axis=1) + self.cz * wi[:, 2] * wo[:, 2]
        n = self.exponent
        lobe = (n + 2.0) / (2.0 * np.pi) * np.maximum(dot, 0.0) ** n
        return self.diffuse / np.pi + lobe[:, None] * self.rho

    def params(self) -> dict:
        return {
            "diffuse": jsonable(self.diffuse),
            "rho": jsonable(self.rho),
            "cx": self.cx,
            "cz": self.cz,
            "exponent": self.exponent,
        }
