"""Fresnel reflectance: exact for dielectrics and conductors, and Schlick's approximation.

One exact formula serves both kinds of interface: the relative index is complex,
``n = eta + i·k`` (k = 0 for a dielectric), and the unpolarised reflectance is the mean of
the s and p terms. Total internal reflection (real ``eta < 1``) falls out of the complex
square root. Every microfacet model takes its Fresnel term from a :class:`Fresnel` here.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from core.errors import ConfigError
from core.materials.models.params import choice, jsonable, rgb

#: Complex refractive indices (eta, k) of metals at 650, 550 and 450 nm (R, G, B),
#: from measured optical constants (refractiveindex.info compilations).
CONDUCTORS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "gold": ((0.18299, 0.42108, 1.3734), (3.4242, 2.3459, 1.7704)),
    "silver": ((0.15943, 0.14512, 0.13547), (3.9291, 3.1900, 2.3808)),
    "copper": ((0.27105, 0.67693, 1.3164), (3.6092, 2.6248, 2.2921)),
    "aluminium": ((1.3456, 0.96521, 0.61722), (7.4746, 6.3995, 5.3031)),
    "chromium": ((3.1071, 3.1812, 2.3230), (3.3314, 3.3291, 3.1350)),
    "iron": ((2.9114, 2.9497, 2.5845), (3.0893, 2.9318, 2.7670)),
    "platinum": ((2.3757, 2.0847, 1.8453), (4.2655, 3.7153, 3.1365)),
    "lead": ((1.9100, 1.8300, 1.4400), (3.5100, 3.4000, 3.1800)),
}

#: The kinds of Fresnel term a microfacet model accepts (besides a metal's name).
KINDS = ("none", "dielectric", "conductor", "schlick")


def reflectance(cos_theta: np.ndarray, eta: np.ndarray, k: np.ndarray | float = 0.0) -> np.ndarray:
    """Exact unpolarised Fresnel reflectance of a smooth interface.

    Parameters
    ----------
    cos_theta : ndarray, shape (N,)
        Cosine of the angle of incidence, in [0, 1].
    eta : ndarray, shape (3,) or scalar
        Real part of the relative index (inside over outside), per channel.
    k : ndarray, shape (3,) or scalar
        Extinction coefficient, per channel; 0 for a dielectric.

    Returns
    -------
    ndarray, shape (N, 3)
        Reflectance in [0, 1]: ``((n-1)/(n+1))²``-like at normal incidence, 1 at grazing.
    """
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)[:, None]
    n2 = (np.asarray(eta, dtype=np.complex128) + 1j * np.asarray(k, dtype=np.float64)) ** 2
    n2 = np.broadcast_to(n2, (3,))
    # u = n·cos θt; the principal root keeps |rs|, |rp| <= 1 (Re u >= 0) for every case.
    u = np.sqrt(n2[None, :] - (1.0 - c * c))
    rs = _ratio(c - u, c + u)
    rp = _ratio(n2 * c - u, n2 * c + u)
    return np.clip(0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2), 0.0, 1.0)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    # den = 0 only for an index of exactly 1 at grazing, where there is no interface: r = 0.
    return np.divide(num, den, out=np.zeros(np.broadcast(num, den).shape, complex), where=den != 0)


def schlick(cos_theta: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """Schlick's approximation ``F0 + (1 - F0)(1 - cos θ)^5``; shapes as :func:`reflectance`."""
    c = np.clip(np.asarray(cos_theta, dtype=np.float64), 0.0, 1.0)[:, None]
    f0 = np.broadcast_to(np.asarray(f0, dtype=np.float64), (3,))
    return f0 + (1.0 - f0) * (1.0 - c) ** 5


class Fresnel(ABC):
    """A Fresnel term ``F(cos θ) -> (N, 3)`` with the parameters that define it."""

    kind: str = ""

    @abstractmethod
    def __call__(self, cos_theta: np.ndarray) -> np.ndarray:
        """Reflectance, shape (N, 3), for cosines of shape (N,)."""

    def params(self) -> dict:
        """``{"fresnel": kind, ...}``: what a model's ``params()`` reports."""
        return {"fresnel": self.kind}


class NoFresnel(Fresnel):
    """F = 1 everywhere: the white-furnace case, isolating the microfacet geometry."""

    kind = "none"

    def __call__(self, cos_theta: np.ndarray) -> np.ndarray:
        return np.ones((np.shape(cos_theta)[0], 3))


class Dielectric(Fresnel):
    """Exact Fresnel of a dielectric of index ``ior`` (relative to air), per channel."""

    kind = "dielectric"

    def __init__(self, ior: object = 1.5) -> None:
        self.ior = rgb(ior, "ior", lo=1.0, hi=4.0)

    def __call__(self, cos_theta: np.ndarray) -> np.ndarray:
        return reflectance(cos_theta, self.ior)

    def params(self) -> dict:
        return {"fresnel": self.kind, "ior": jsonable(self.ior)}


class Conductor(Fresnel):
    """Exact Fresnel of a metal with complex index ``eta + i·k`` per channel."""

    kind = "conductor"

    def __init__(self, eta: object, k: object) -> None:
        self.eta = rgb(eta, "eta", lo=0.01, hi=20.0)
        self.k = rgb(k, "k", lo=0.0, hi=20.0)

    def __call__(self, cos_theta: np.ndarray) -> np.ndarray:
        return reflectance(cos_theta, self.eta, self.k)

    def params(self) -> dict:
        return {"fresnel": self.kind, "eta": jsonable(self.eta), "k": jsonable(self.k)}


class Schlick(Fresnel):
    """Schlick's approximation with normal-incidence reflectance ``f0`` per channel."""

    kind = "schlick"

    def __init__(self, f0: object = 0.04) -> None:
        self.f0 = rgb(f0, "f0", lo=0.0, hi=1.0)

    def __call__(self, cos_theta: np.ndarray) -> np.ndarray:
        return schlick(cos_theta, self.f0)

    def params(self) -> dict:
        return {"fresnel": self.kind, "f0": jsonable(self.f0)}


def make_fresnel(
    kind: str,
    *,
    ior: object = 1.5,
    eta: object | None = None,
    k: object | None = None,
    f0: object = 0.04,
) -> Fresnel:
    """Build a Fresnel term from flat model parameters.

    Parameters
    ----------
    kind : str
        ``"none"``, ``"dielectric"`` (uses ``ior``), ``"conductor"`` (needs ``eta`` and ``k``),
        ``"schlick"`` (uses ``f0``), or a metal of :data:`CONDUCTORS` (``"gold"``, ...).
    """
    metal = str(kind).strip().lower()
    metal = {"aluminum": "aluminium", "chrome": "chromium"}.get(metal, metal)
    if metal in CONDUCTORS:
        return Conductor(*CONDUCTORS[metal])
    kind = choice(kind, "fresnel", (*KINDS, *CONDUCTORS))
    if kind == "none":
        return NoFresnel()
    if kind == "dielectric":
        return Dielectric(ior)
    if kind == "schlick":
        return Schlick(f0)
    if eta is None or k is None:
        raise ConfigError(
            f"conductor Fresnel needs eta and k, or name a metal ({', '.join(CONDUCTORS)})"
        )
    return Conductor(eta, k)
