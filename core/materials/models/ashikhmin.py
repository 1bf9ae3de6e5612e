"""Ashikhmin-Shirley (2000) isotropic anisotropic-Phong BRDF."""

from __future__ import annotations

import numpy as np

from core.materials.models.base import Material
from core.materials.models.fresnel import schlick
from core.materials.models.params import jsonable, rgb, scalar


class AshikhminShirley(Material):
    """Ashikhmin and Shirley's Phong-lobe model with its coupled diffuse term (n_u = n_v = n).

    ``fs = (n + 1)/(8π) · (cos θh)^n / (cos θd · max(cos θi, cos θo)) · F(cos θd)``,
    F Schlick's with ``F0 = Rs``;
    ``fd = 28 Rd/(23π) · (1 - Rs) · (1 - (1 - cos θi/2)^5) · (1 - (1 - cos θo/2)^5)``.

    The diffuse term is normalised so that ``Rd + Rs <= 1`` reflects no more than arrives.

    Parameters
    ----------
    diffuse : float or 3 floats, keyword-only
        Rd in [0, 1].
    specular : float or 3 floats, keyword-only
        Rs, normal-incidence specular reflectance, in [0, 1].
    exponent : float, keyword-only
        Phong exponent n in [1, 100000].
    name : str, keyword-only
    """

    model = "ashikhmin-shirley"

    def __init__(
        self,
        *,
        diffuse: object = 0.5,
        specular: object = 0.05,
        exponent: float = 100.0,
        name: str = "",
    ) -> None:
        super().__init__(name)
        self.diffuse = rgb(diffuse, "diffuse", hi=1.0)
        self.specular = rgb(specular, "specular", hi=1.0)
        self.exponent = scalar(exponent, "exponent", lo=1.0, hi=1e5)

    def _eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        cos_i, cos_o = wi[:, 2], wo[:, 2]
        h = wi + wo
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        cos_d = np.sum(wi * h, axis=1)
        n = self.exponent
        lobe = (n + 1.0) / (8.0 * np.pi) * h[:, 2] ** n / (cos_d * np.maximum(cos_i, cos_o))
        spec = lobe[:, None] * schlick(cos_d, self.specular)
        rim = (1.0 - (1.0 - 0.5 * cos_i) ** 5) * (1.0 - (1.0 - 0.5 * cos_o) ** 5)
        diff = 28.0 / (23.0 * np.pi) * self.diffuse * (1.0 - self.specular) * rim[:, None]
        return spec + diff

    def params(self) -> dict:
        return {
            "diffuse": jsonable(self.diffuse),
            "specular": jsonable(self.specular),
            "exponent": self.exponent,
        }
