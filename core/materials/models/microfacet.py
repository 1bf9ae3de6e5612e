"""Cook-Torrance microfacet reflection (GGX or Beckmann) with an optional diffuse base.

``f = s·D(h)·G2(wi, wo)·F(wi·h) / (4 cos θi cos θo)
    + ρd/π · (1 - F(cos θi)) · (1 - F(cos θo))``

The diffuse base is light that crossed the specular interface twice, so it is weighted by
the Fresnel transmittance at both directions: symmetric (reciprocal) and, with
``s <= 1`` and ``ρd <= 1``, reflecting no more than arrives. This is how brdflab models
plastics and paints (a diffuse pigment under a glossy coat); metals use ``diffuse=0``.
"""

from __future__ import annotations

import numpy as np

from core.materials.models.base import Material
from core.materials.models.fresnel import make_fresnel
from core.materials.models.ndf import (
    SHADOWING,
    BeckmannDistribution,
    Distribution,
    GGXDistribution,
    smith_g,
)
from core.materials.models.params import choice, jsonable, rgb, scalar


class Microfacet(Material):
    """Microfacet specular lobe over an optional diffuse base.

    Parameters
    ----------
    roughness : float, keyword-only
        Distribution width α in [0.001, 1] (GGX α or Beckmann RMS slope).
    fresnel : str, keyword-only
        ``"dielectric"`` (``ior``), ``"conductor"`` (``eta``, ``k``), ``"schlick"`` (``f0``),
        ``"none"`` (F = 1) or a metal name from :data:`core.materials.models.fresnel.CONDUCTORS`.
    ior : float or 3 floats, keyword-only
        Dielectric index of refraction relative to air.
    eta, k : float or 3 floats, keyword-only
        Complex index of a conductor, per channel.
    f0 : float or 3 floats, keyword-only
        Schlick's normal-incidence reflectance.
    specular : float or 3 floats, keyword-only
        Scale ``s`` of the specular lobe in [0, 1].
    diffuse : float or 3 floats, keyword-only
        Albedo ``ρd`` in [0, 1] of the diffuse base (0: none).
    shadowing : {"correlated", "separable"}, keyword-only
        Smith masking-shadowing form.
    name : str, keyword-only
    """

    distribution: type[Distribution] = GGXDistribution

    def __init__(
        self,
        *,
        roughness: float = 0.2,
        fresnel: str = "dielectric",
        ior: object = 1.5,
        eta: object | None = None,
        k: object | None = None,
        f0: object = 0.04,
        specular: object = 1.0,
        diffuse: object = 0.0,
        shadowing: str = "correlated",
        name: str = "",
    ) -> None:
        super().__init__(name)
        self.roughness = scalar(roughness, "roughness", lo=1e-3, hi=1.0)
        self.ndf = self.distribution(self.roughness)
        self.fresnel = make_fresnel(fresnel, ior=ior, eta=eta, k=k, f0=f0)
        self.specular = rgb(specular, "specular", hi=1.0)
        self.diffuse = rgb(diffuse, "diffuse", hi=1.0)
        self.shadowing = choice(shadowing, "shadowing", SHADOWING)

    def _eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        cos_i, cos_o = wi[:, 2], wo[:, 2]
        h = wi + wo
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        cos_d = np.sum(wi * h, axis=1)
        d = self.ndf.d(h[:, 2])
        g = smith_g(self.ndf, cos_i, cos_o, form=self.shadowing)
        spec = (d * g / (4.0 * cos_i * cos_o))[:, None] * self.fresnel(cos_d) * self.specular
        if not np.any(self.diffuse):
            return spec
        through = (1.0 - self.fresnel(cos_i)) * (1.0 - self.fresnel(cos_o))
        return spec + self.diffuse / np.pi * through

    def params(self) -> dict:
        return {
            "roughness": self.roughness,
            **self.fresnel.params(),
            "specular": jsonable(self.specular),
            "diffuse": jsonable(self.diffuse),
            "shadowing": self.shadowing,
        }


class GGX(Microfacet):
    """Cook-Torrance with the GGX (Trowbridge-Reitz) distribution; see :class:`Microfacet`."""

    model = "ggx"
    distribution = GGXDistribution


class Beckmann(Microfacet):
    """Cook-Torrance with the Beckmann distribution; see :class:`Microfacet`."""

    model = "beckmann"
    distribution = BeckmannDistribution
