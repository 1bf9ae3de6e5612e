"""A deterministic library of varied, physically plausible analytic materials.

It is the synthetic corpus brdflab learns from when no measured database is at hand, so it
spans what the MERL database holds: matte and rough diffuse, plastics and glossy paints
(pigment under a dielectric coat), metals with measured complex indices, metallic paints,
Ward and Ashikhmin-Shirley fits, Lafortune retro-reflective and off-specular lobes, and
two-lobe mixtures. Every material conserves energy (albedo <= 1) and is reciprocal.

Material ``i`` is drawn from its own generator seeded by ``(seed, i)``, so a shorter list
is a prefix of a longer one and adding a recipe elsewhere never reshuffles the rest.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable

import numpy as np

from core.materials.models.ashikhmin import AshikhminShirley
from core.materials.models.base import Material
from core.materials.models.fresnel import CONDUCTORS
from core.materials.models.lafortune import Lafortune
from core.materials.models.lambert import Lambert, OrenNayar
from core.materials.models.microfacet import GGX, Beckmann
from core.materials.models.mixture import Mixture
from core.materials.models.ward import Ward

_HUES = ("red", "orange", "yellow", "lime", "green", "teal", "cyan", "blue", "violet", "magenta")


def _colour(
    rng: np.random.Generator, *, lo: float = 0.03, hi: float = 0.9
) -> tuple[np.ndarray, str]:
    """A pigment albedo (linear RGB in [lo, hi]) and a word for it."""
    hue, sat = rng.random(), rng.uniform(0.0, 0.9)
    value = np.exp(rng.uniform(np.log(lo), np.log(hi)))  # dark colours as likely as bright
    rgb = np.clip(np.array(colorsys.hsv_to_rgb(hue, sat, value)), lo * 0.5, hi)
    if sat < 0.15:
        word = "white" if value > 0.6 else "black" if value < 0.08 else "grey"
    else:
        word = ("dark-" if value < 0.15 else "") + _HUES[int(hue * len(_HUES)) % len(_HUES)]
    return np.round(rgb, 4), word


def _metal(rng: np.random.Generator) -> str:
    return str(rng.choice(list(CONDUCTORS)))


def _rough(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.round(np.exp(rng.uniform(np.log(lo), np.log(hi))), 4))


def _diffuse(rng: np.random.Generator) -> Material:
    rgb, word = _colour(rng)
    return Lambert(albedo=rgb, name=f"{word}-diffuse")


def _matte(rng: np.random.Generator) -> Material:
    rgb, word = _colour(rng)
    sigma = round(float(rng.uniform(0.15, 0.9)), 3)
    variant = str(rng.choice(["qualitative", "fujii"]))
    # The qualitative model overshoots its albedo by < 1 % at grazing; keep ρ <= 0.9.
    return OrenNayar(
        albedo=np.minimum(rgb, 0.9), sigma=sigma, variant=variant, name=f"{word}-matte-s{sigma:g}"
    )


def _plastic(rng: np.random.Generator) -> Material:
    rgb, word = _colour(rng)
    cls = GGX if rng.random() < 0.6 else Beckmann
    alpha = _rough(rng, 0.03, 0.5)
    ior = round(float(rng.uniform(1.4, 1.7)), 3)
    return cls(roughness=alpha, ior=ior, diffuse=rgb, name=f"{word}-plastic-{cls.model}-a{alpha:g}")


def _paint(rng: np.random.Generator) -> Material:
    rgb, word = _colour(rng, hi=0.8)
    alpha = _rough(rng, 0.005, 0.05)
    return GGX(roughness=alpha, ior=1.5, diffuse=rgb, name=f"{word}-gloss-paint-a{alpha:g}")


def _metal_ggx(rng: np.random.Generator) -> Material:
    metal, alpha = _metal(rng), _rough(rng, 0.01, 0.5)
    return GGX(roughness=alpha, fresnel=metal, name=f"{metal}-ggx-a{alpha:g}")


def _metal_beckmann(rng: np.random.Generator) -> Material:
    metal, alpha = _metal(rng), _rough(rng, 0.01, 0.4)
    shadowing = str(rng.choice(["correlated", "separable"]))
    return Beckmann(
        roughness=alpha, fresnel=metal, shadowing=shadowing, name=f"{metal}-beckmann-a{alpha:g}"
    )


def _metallic_paint(rng: np.random.Generator) -> Material:
    """Flakes of a tinted metal in a binder, under a smooth clear coat."""
    rgb, word = _colour(rng, lo=0.1, hi=0.8)
    metal = _metal(rng)
    coat = GGX(roughness=_rough(rng, 0.01, 0.04), ior=1.5, diffuse=np.round(rgb * 0.5, 4))
    flakes = GGX(roughness=_rough(rng, 0.15, 0.45), fresnel=metal, specular=rgb)
    share = round(float(rng.uniform(0.3, 0.6)), 3)
    return Mixture([(1.0 - share, coat), (share, flakes)], name=f"{word}-{metal}-metallic-paint")


def _ward(rng: np.random.Generator) -> Material:
    rgb, word = _colour(rng)
    spec = round(float(rng.uniform(0.02, 0.2)), 4)
    alpha = _rough(rng, 0.03, 0.5)
    return Ward(
        diffuse=np.round(rgb * (1.0 - spec), 4),
        specular=spec,
        alpha=alpha,
        name=f"{word}-ward-a{alpha:g}",
    )


def _ashikhmin(rng: np.random.Generator) -> Material:
    rgb, word = _colour(rng)
    spec = round(float(rng.uniform(0.03, 0.3)), 4)
    exponent = round(float(np.exp(rng.uniform(np.log(10.0), np.log(5000.0)))), 1)
    return AshikhminShirley(
        diffuse=rgb, specular=spec, exponent=exponent, name=f"{word}-ashikhmin-n{exponent:g}"
    )


def _retro(rng: np.random.Generator) -> Material:
    """Dusty or beaded surfaces: light thrown back towards the source."""
    rgb, word = _colour(rng)
    rho = round(float(rng.uniform(0.1, 0.4)), 3)
    exponent = round(float(rng.uniform(3.0, 40.0)), 2)
    c = round(float(rng.uniform(0.8, 1.0)), 3)
    return Lafortune(
        diffuse=np.round(rgb * (1.0 - rho), 4),
        rho=rho,
        cx=c,
        cz=c,
        exponent=exponent,
        name=f"{word}-retro-lafortune-n{exponent:g}",
    )


def _off_specular(rng: np.random.Generator) -> Material:
    """A mirror-ish lobe that tilts towards grazing (-Cx > Cz), plus a retro lobe."""
    rgb, word = _colour(rng)
    cz = round(float(rng.uniform(0.6, 0.95)), 3)
    rho = round(float(rng.uniform(0.2, 0.5)), 3)
    spec = Lafortune(
        diffuse=np.round(rgb * (1.0 - rho), 4),
        rho=rho,
        cx=-1.0,
        cz=cz,
        exponent=round(float(rng.uniform(5.0, 60.0)), 2),
    )
    retro = Lafortune(
        diffuse=0.0, rho=1.0, cx=0.9, cz=0.9, exponent=round(float(rng.uniform(2.0, 10.0)), 2)
    )
    w = round(float(rng.uniform(0.05, 0.2)), 3)
    return Mixture([(1.0 - w, spec), (w, retro)], name=f"{word}-off-specular-cz{cz:g}")


def _two_lobe(rng: np.random.Generator) -> Material:
    """A sharp and a hazy specular lobe over one pigment (MERL's phenolics look so)."""
    rgb, word = _colour(rng)
    sharp, hazy = _rough(rng, 0.01, 0.06), _rough(rng, 0.15, 0.5)
    haze = round(float(rng.uniform(0.2, 0.6)), 3)
    return Mixture(
        [
            (1.0 - haze, GGX(roughness=sharp, ior=1.5, diffuse=rgb)),
            (haze, Beckmann(roughness=hazy, ior=1.5, diffuse=rgb)),
        ],
        name=f"{word}-two-lobe-a{sharp:g}-{hazy:g}",
    )


#: Recipes in the order materials cycle through them.
RECIPES: tuple[Callable[[np.random.Generator], Material], ...] = (
    _diffuse,
    _plastic,
    _metal_ggx,
    _matte,
    _paint,
    _metal_beckmann,
    _ward,
    _metallic_paint,
    _ashikhmin,
    _retro,
    _two_lobe,
    _off_specular,
)


def synthetic_materials(n: int = 120, *, seed: int = 0) -> list[Material]:
    """``n`` varied analytic materials with unique descriptive names.

    Parameters
    ----------
    n : int
        How many (any n >= 0; the recipes cycle, so every n >= 12 holds every kind).
    seed : int, keyword-only
        The same seed gives the same materials, parameters and names.

    Returns
    -------
    list of Material
        Names are ``"<description>-<index>"``, e.g. ``"gold-ggx-a0.12-002"``.
    """
    out = []
    for i in range(int(n)):
        rng = np.random.default_rng([int(seed), i])
        material = RECIPES[i % len(RECIPES)](rng)
        material.name = f"{material.name}-{i:03d}"
        out.append(material)
    return out
