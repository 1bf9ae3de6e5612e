"""Radiance of a sphere under a point light, as the bench's camera sees it.

The forward model of a measurement: pixel radiance ``L = f(wi, wo)·E`` with the point
light's irradiance ``E = I·cos θi/d²`` (:mod:`core.acquisition.bench`). The simulated camera renders
with it; the acquisition pipeline inverts it (``f = L/E``) with the same geometry.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from core.acquisition.bench import (
    PinholeCamera,
    Sphere,
    SpherePixels,
    light_terms,
    local_directions,
    ray_hits,
    sphere_pixels,
)

#: ``f(wi, wo) -> (N, 3)`` in 1/sr for local directions (N, 3).
BrdfFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


class SphereRender(NamedTuple):
    """Per-pixel quantities of a rendered sphere (N pixels whose ray hits it).

    Attributes
    ----------
    pixels : ndarray, shape (N, 2), int
        ``(col, row)``.
    radiance : ndarray, shape (N, 3)
        RGB radiance towards the camera, intensity units per mm² per sr.
    irradiance : ndarray, shape (N,)
        ``I·max(cos θi, 0)/d²``.
    wi, wo : ndarray, shape (N, 3)
        Local directions to the light and to the camera (z = normal).
    """

    pixels: np.ndarray
    radiance: np.ndarray
    irradiance: np.ndarray
    wi: np.ndarray
    wo: np.ndarray


def render_sphere(
    camera: PinholeCamera,
    sphere: Sphere,
    light_position: np.ndarray,
    brdf: BrdfFunction,
    *,
    intensity: float = 1.0,
    hits: SpherePixels | None = None,
) -> SphereRender:
    """Radiance at every pixel that sees the sphere.

    Parameters
    ----------
    camera, sphere
        The bench (world mm).
    light_position : ndarray, shape (3,)
        The point light, world mm.
    brdf : callable
        ``brdf(wi, wo) -> (N, 3)`` in 1/sr, e.g. a material's or a table's ``eval``. Only
        called for lit points; NaN (unmeasured bins) is rendered as zero.
    intensity : float, keyword-only
        Radiant intensity of the light.
    hits : SpherePixels, keyword-only
        :func:`core.acquisition.bench.sphere_pixels` of this camera and sphere, when the caller
        keeps them across renders (they depend on neither light nor material).

    Returns
    -------
    SphereRender
    """
    if hits is None:
        hits = sphere_pixels(camera, sphere)
    wi, wo = local_directions(hits.points, hits.normals, light_position, camera.centre)
    terms = light_terms(hits.points, hits.normals, light_position, intensity=intensity)
    radiance = np.zeros((len(hits.pixels), 3))
    lit = (terms.irradiance > 0) & (wo[:, 2] > 0)
    if lit.any():
        f = np.asarray(brdf(wi[lit], wo[lit]), dtype=float)
        radiance[lit] = np.nan_to_num(f, nan=0.0) * terms.irradiance[lit, None]
    return SphereRender(hits.pixels, radiance, terms.irradiance, wi, wo)


def subpixel_offsets(samples: int) -> np.ndarray:
    """Offsets (dx, dy) of a ``samples`` × ``samples`` stratified grid within a pixel, (S², 2)."""
    if samples < 1:
        raise ValueError(f"samples must be at least 1, got {samples}")
    t = (np.arange(samples) + 0.5) / samples - 0.5
    dx, dy = np.meshgrid(t, t)
    return np.stack([dx.ravel(), dy.ravel()], axis=1)


def pixel_means(
    camera: PinholeCamera,
    sphere: Sphere,
    light_position: np.ndarray,
    brdf: BrdfFunction,
    pixels: np.ndarray,
    *,
    samples: int,
    intensity: float = 1.0,
    light_points: np.ndarray | None = None,
) -> np.ndarray:
    """Radiance averaged over the area of each pixel, as a photosite integrates it.

    Near the specular peak the BRDF changes by a large factor across one pixel, so the value
    at its centre is not what the pixel collects. ``samples`` × ``samples`` stratified rays
    per pixel; a ray that misses the sphere or sees it unlit adds zero. A light of finite
    size is ``light_points``, each a point light of an equal part of the intensity.

    Parameters
    ----------
    camera, sphere, light_position, brdf
        As :func:`render_sphere`.
    pixels : ndarray, shape (N, 2), int
        ``(col, row)``.
    samples : int, keyword-only
        Rays per pixel along each axis (1: the centre only).
    intensity : float, keyword-only
    light_points : ndarray, shape (n, 3), keyword-only
        Points over the light's extent (:meth:`core.acquisition.bench.LightArm.light_points`);
        None: the point ``light_position``.

    Returns
    -------
    ndarray, shape (N, 3)
    """
    offsets = subpixel_offsets(samples)
    k = len(offsets)
    uv = (np.asarray(pixels, dtype=float)[:, None, :] + offsets[None]).reshape(-1, 2)
    hit, points, normals = ray_hits(camera, sphere, uv)
    radiance = np.zeros((uv.shape[0], 3))
    lights = np.atleast_2d(light_position if light_points is None else light_points)
    inner = np.zeros((int(hit.sum()), 3))
    for light in lights:
        wi, wo = local_directions(points, normals, light, camera.centre)
        terms = light_terms(points, normals, light, intensity=intensity / len(lights))
        lit = (terms.irradiance > 0) & (wo[:, 2] > 0)
        if lit.any():
            f = np.asarray(brdf(wi[lit], wo[lit]), dtype=float)
            inner[lit] += np.nan_to_num(f, nan=0.0) * terms.irradiance[lit, None]
    radiance[hit] = inner
    return radiance.reshape(-1, k, 3).mean(axis=1)


def to_image(pixels: np.ndarray, values: np.ndarray, *, width: int, height: int) -> np.ndarray:
    """Scatter per-pixel values into an image, zero elsewhere.

    Parameters
    ----------
    pixels : ndarray, shape (N, 2), int
        ``(col, row)``.
    values : ndarray, shape (N,) or (N, C)
    width, height : int, keyword-only

    Returns
    -------
    ndarray, shape (height, width) or (height, width, C), float64
    """
    values = np.asarray(values, dtype=float)
    image = np.zeros((height, width, *values.shape[1:]))
    image[pixels[:, 1], pixels[:, 0]] = values
    return image
