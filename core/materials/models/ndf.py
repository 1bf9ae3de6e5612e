"""Isotropic microfacet normal distributions and their Smith masking functions.

Each distribution gives ``D(cos θh)`` (1/sr, normalised so that ∫ D(h) cos θh dω = 1 over
the hemisphere) and the Smith ``Λ(cos θ)`` that goes with it; masking-shadowing is built
from Λ in :func:`smith_g` (Heitz 2014, "Understanding the Masking-Shadowing Function").
The width ``alpha`` is the slope RMS (Beckmann) or the GGX α, not a "perceptual" roughness.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from scipy.special import erfc

from core.materials.models.params import choice

_SQRT_PI = np.sqrt(np.pi)


def _tan2(cos_theta: np.ndarray) -> np.ndarray:
    c2 = np.square(cos_theta)
    return (1.0 - c2) / c2


class Distribution(ABC):
    """A microfacet normal distribution of width ``alpha``."""

    name: str = ""

    def __init__(self, alpha: float) -> None:
        self.alpha = float(alpha)

    @abstractmethod
    def d(self, cos_h: np.ndarray) -> np.ndarray:
        """D(h), 1/sr, for ``cos θh`` in (0, 1], shape (N,)."""

    @abstractmethod
    def smith_lambda(self, cos_theta: np.ndarray) -> np.ndarray:
        """Smith Λ for a direction with ``cos θ`` in (0, 1], shape (N,)."""


class GGXDistribution(Distribution):
    """Trowbridge-Reitz / GGX (Walter et al. 2007)."""

    name = "ggx"

    def d(self, cos_h: np.ndarray) -> np.ndarray:
        a2 = self.alpha**2
        c2 = np.square(cos_h)
        return a2 / (np.pi * np.square(c2 * (a2 - 1.0) + 1.0))

    def smith_lambda(self, cos_theta: np.ndarray) -> np.ndarray:
        return 0.5 * (np.sqrt(1.0 + self.alpha**2 * _tan2(cos_theta)) - 1.0)


class BeckmannDistribution(Distribution):
    """Beckmann (Gaussian slopes of RMS ``alpha``)."""

    name = "beckmann"

    def d(self, cos_h: np.ndarray) -> np.ndarray:
        c2 = np.square(cos_h)
        return np.exp(-_tan2(cos_h) / self.alpha**2) / (np.pi * self.alpha**2 * c2 * c2)

    def smith_lambda(self, cos_theta: np.ndarray) -> np.ndarray:
        sin_theta = np.sqrt(np.maximum(1.0 - np.square(cos_theta), 0.0))
        # a = cot θ / α, infinite at the normal where Λ = 0; keep it finite to avoid 0/0.
        a = cos_theta / (self.alpha * np.maximum(sin_theta, 1e-300))
        a = np.minimum(a, 1e8)
        return 0.5 * (np.exp(-a * a) / (a * _SQRT_PI) - erfc(a))


#: Masking-shadowing forms: height-correlated ``1/(1+Λi+Λo)`` or separable ``G1(i)·G1(o)``.
SHADOWING = ("correlated", "separable")


def smith_g(
    dist: Distribution, cos_i: np.ndarray, cos_o: np.ndarray, *, form: str = "correlated"
) -> np.ndarray:
    """Smith masking-shadowing G2 for reflection, shape (N,).

    Parameters
    ----------
    dist : Distribution
    cos_i, cos_o : ndarray, shape (N,)
        Cosines of the two directions, in (0, 1].
    form : {"correlated", "separable"}, keyword-only
    """
    form = choice(form, "shadowing", SHADOWING)
    lam_i = dist.smith_lambda(cos_i)
    lam_o = dist.smith_lambda(cos_o)
    if form == "correlated":
        return 1.0 / (1.0 + lam_i + lam_o)
    return 1.0 / ((1.0 + lam_i) * (1.0 + lam_o))
