"""Preview images of a BRDF, the views Disney's BRDF Explorer shows for measured data.

- :func:`sphere`: a sphere lit by a distant point light, seen by an orthographic camera;
- :func:`slice_image`: the θh × θd table at one φd, as stored (θh in its square-root index space);
- :func:`polar`: the BRDF in the plane of incidence as a function of θo, curves and a drawn plot.

:func:`sphere` and :func:`slice_image` return float32 linear RGB in physical units;
:func:`to_srgb8` tone-maps them for display and :func:`write_png` writes the result.
The renderer is for previews: the simulated rig camera has its own geometry.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from core.atomic import atomic_write
from core.brdf import TabulatedBrdf
from core.errors import BrdflabError, ConfigError
from core.grid import Grid

Evaluator = Callable[[np.ndarray, np.ndarray], np.ndarray]

INTERPOLATIONS = ("trilinear", "nearest")
SCALES = ("log", "linear")
#: Default light of :func:`sphere`: 45° off the view direction, from the upper left.
DEFAULT_LIGHT = (np.pi / 4, 3 * np.pi / 4)
#: Pixels evaluated per call, to bound the memory of large renders.
CHUNK = 1 << 18
#: Colour of unmeasured bins in the uint8 previews: "no data" differs from a black material.
UNMEASURED_RGB = (70, 70, 78)


# -- evaluation ---------------------------------------------------------------------------------


def _evaluator(brdf: Any, interpolation: str) -> Evaluator:
    """``f(wi, wo) -> (N, 3)`` of a table (by ``interpolation``) or of an analytic material."""
    if interpolation not in INTERPOLATIONS:
        raise ConfigError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}")
    if isinstance(brdf, TabulatedBrdf):
        return brdf.eval_trilinear if interpolation == "trilinear" else brdf.eval
    if callable(getattr(brdf, "eval", None)):
        return brdf.eval  # an analytic core.materials.models Material: nothing to interpolate
    raise TypeError(f"cannot evaluate a {type(brdf).__name__} as a BRDF")


def _eval_chunked(fn: Evaluator, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    out = np.empty((wi.shape[0], 3))
    for start in range(0, wi.shape[0], CHUNK):
        sl = slice(start, start + CHUNK)
        out[sl] = fn(wi[sl], wo[sl])
    return out


def light_direction(light: Any) -> np.ndarray:
    """A light given as (θ, φ) radians or as a 3-vector → unit vector (3,), camera frame.

    θ is measured from the view direction (+z, towards the camera), φ in the image plane
    from +x (right) towards +y (up).
    """
    v = np.asarray(light, dtype=np.float64)
    if v.shape == (2,):
        theta, phi = v
        v = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ConfigError(f"light must be (theta, phi) or a non-zero direction, got {light!r}")
    return v / np.linalg.norm(v)


# -- the lit sphere -----------------------------------------------------------------------------


def sphere_normals(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Normals of a unit sphere filling a ``size`` × ``size`` image, at pixel centres.

    Returns
    -------
    normals : ndarray, shape (size, size, 3)
        Unit normals, camera frame (x right, y up, z towards the camera); 0 outside the disk.
    inside : ndarray of bool, shape (size, size)
        Pixels whose centre lies on the sphere.
    """
    if int(size) < 1:
        raise ConfigError(f"image size must be a positive integer, got {size!r}")
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)  # row 0 is the top of the image
    r2 = x * x + y * y
    inside = r2 < 1.0
    z = np.sqrt(np.clip(1.0 - r2, 0.0, None))
    normals = np.where(inside[..., None], np.stack([x, y, z], axis=-1), 0.0)
    return normals, inside


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangents of unit normals (N, 3) with z ≥ 0 (Duff et al. 2017, sign +1)."""
    a = -1.0 / (1.0 + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + n[:, 0] ** 2 * a, b, -n[:, 0]], axis=-1)
    s = np.stack([b, 1.0 + n[:, 1] ** 2 * a, -n[:, 1]], axis=-1)
    return t, s


def sphere(
    brdf: Any,
    *,
    size: int = 256,
    light: Any = DEFAULT_LIGHT,
    intensity: float = 1.0,
    interpolation: str = "trilinear",
    alpha: bool = False,
) -> np.ndarray:
    """Render a sphere of the material under a distant point light.

    The camera is orthographic and looks down −z, so every pixel sees along wo = +z.
    Each pixel's radiance is ``f(wi, wo) · cos θi · E``; isotropy makes the tangent
    frame's azimuth irrelevant. Unmeasured bins render black.

    Parameters
    ----------
    brdf : TabulatedBrdf or object with ``eval(wi, wo) -> (N, 3)``
    size : int, keyword-only
        Image width and height in pixels; the sphere fills the image.
    light : (θ, φ) radians or 3-vector, keyword-only
        Direction towards the light, camera frame (see :func:`light_direction`).
    intensity : float, keyword-only
        Irradiance E the light gives a surface facing it (W/m² or any radiometric unit).
    interpolation : {"trilinear", "nearest"}, keyword-only
        Table lookup: smooth, or nearest bin exactly as MERL's reader.
    alpha : bool, keyword-only
        Append an alpha channel, 1 on the sphere and 0 on the background.

    Returns
    -------
    ndarray, shape (size, size, 3) or (size, size, 4), float32
        Linear RGB radiance (units of E per sr), black background.
    """
    fn = _evaluator(brdf, interpolation)
    normals, inside = sphere_normals(size)
    to_light = light_direction(light)
    n = normals[inside]
    cos_i = n @ to_light
    lit = cos_i > 0.0
    n, cos_i = n[lit], cos_i[lit]
    t, s = _tangents(n)
    wi = np.stack([t @ to_light, s @ to_light, cos_i], axis=-1)
    wo = np.stack([t[:, 2], s[:, 2], n[:, 2]], axis=-1)  # the view (0, 0, 1) in the local frame
    f = np.nan_to_num(_eval_chunked(fn, wi, wo), nan=0.0)
    radiance = np.zeros((int(inside.sum()), 3))
    radiance[lit] = f * (cos_i * intensity)[:, None]
    img = np.zeros((size, size, 4 if alpha else 3), dtype=np.float32)
    img[inside, :3] = radiance
    if alpha:
        img[..., 3] = inside
    return img


# -- the θh × θd slice --------------------------------------------------------------------------


def slice_image(brdf: TabulatedBrdf | np.ndarray, *, phi_d: float = np.pi / 2) -> np.ndarray:
    """The table at the φd bin that holds ``phi_d``: θh rows × θd columns, as BRDF Explorer.

    Parameters
    ----------
    brdf : TabulatedBrdf or ndarray, shape (3, n_th, n_td, n_pd)
    phi_d : float, keyword-only
        Radians; folded by reciprocity and mapped to its bin as the reader does.

    Returns
    -------
    ndarray, shape (n_th, n_td, 3), float32
        BRDF in 1/sr; row i is θh bin i (square-root spacing), column j θd bin j;
        NaN where a bin is unmeasured.
    """
    values = brdf.values if isinstance(brdf, TabulatedBrdf) else np.asarray(brdf)
    if values.ndim != 4 or values.shape[0] != 3:
        raise ConfigError(f"expected values of shape (3, n_th, n_td, n_pd), got {values.shape}")
    k = int(Grid(*values.shape[1:]).phi_d_index(phi_d))
    return np.moveaxis(values[:, :, :, k], 0, -1).astype(np.float32)


# -- the polar plot of the incidence plane ------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PolarPlot:
    """The BRDF in the plane of incidence at one θi, and its drawing.

    Attributes
    ----------
    theta_i : float
        Radians.
    theta_o : ndarray, shape (n,)
        Signed outgoing angle, radians in (−π/2, π/2): positive on the mirror side
        (φo = π; the mirror direction is θo = θi), negative towards the light (φo = 0).
    values : ndarray, shape (n, 3)
        BRDF in 1/sr per channel; NaN where unmeasured.
    scale : {"log", "linear"}
        Radial scale of the drawing.
    image : ndarray, shape (H, W, 3), uint8
        The plot, sRGB, ready for :func:`write_png`; light from the left, mirror lobe right.
    """

    theta_i: float
    theta_o: np.ndarray
    values: np.ndarray
    scale: str
    image: np.ndarray


def slice_rgb8(table: TabulatedBrdf | np.ndarray, *, phi_d: float = np.pi / 2) -> np.ndarray:
    """The θh × θd slice at ``phi_d`` (radians), log-compressed, as uint8 RGB.

    Parameters
    ----------
    table : TabulatedBrdf or ndarray (3, n_th, n_td, n_pd)
        Values in 1/sr, NaN where unmeasured.
    phi_d : float, keyword-only
        Radians; the φd bin holding it.

    Returns
    -------
    ndarray (n_th, n_td, 3) uint8
        One exposure for all channels (keeps the colour); unmeasured bins
        :data:`UNMEASURED_RGB`, so "no data" differs from a black material.
    """
    img = slice_image(table, phi_d=phi_d).astype(np.float64)
    missing = ~np.all(np.isfinite(img), axis=-1)
    out = np.empty((*img.shape[:2], 3), dtype=np.uint8)
    out[:] = UNMEASURED_RGB
    if missing.all():
        return out
    comp = log_compress(img)
    top = float(np.nanmax(comp)) or 1.0
    # The log already spreads the decades; an sRGB curve on top would wash them out.
    lit = np.round(np.clip(np.nan_to_num(comp / top, nan=0.0), 0.0, 1.0) * 255).astype(np.uint8)
    out[~missing] = lit[~missing]
    return out


def incidence_plane(theta_i: float, theta_o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directions (wi, wo), each (n, 3), for signed θo in the plane of incidence (φi = 0)."""
    theta_o = np.asarray(theta_o, dtype=np.float64)
    wi = np.broadcast_to([np.sin(theta_i), 0.0, np.cos(theta_i)], (theta_o.size, 3))
    wo = np.stack([-np.sin(theta_o), np.zeros_like(theta_o), np.cos(theta_o)], axis=-1)
    return np.ascontiguousarray(wi), wo


def polar(
    brdf: Any,
    *,
    theta_i: float,
    samples: int = 180,
    scale: str = "log",
    decades: int = 3,
    size: int = 512,
    interpolation: str = "trilinear",
) -> PolarPlot:
    """The BRDF in the plane of incidence (φo = 0 and π) as a function of θo.

    Parameters
    ----------
    brdf : TabulatedBrdf or object with ``eval(wi, wo) -> (N, 3)``
    theta_i : float, keyword-only
        Incident polar angle, radians in [0, π/2).
    samples : int, keyword-only
        Number of θo values, at the centres of equal arcs over (−π/2, π/2).
    scale : {"log", "linear"}, keyword-only
        Radial scale: ``decades`` decades below the maximum's decade, or linear from 0.
    decades : int, keyword-only
    size : int, keyword-only
        Image width in pixels (height 0.6 × width).
    interpolation : {"trilinear", "nearest"}, keyword-only

    Returns
    -------
    PolarPlot
    """
    if not 0.0 <= theta_i < np.pi / 2:
        raise ConfigError(f"theta_i must lie in [0, 90) degrees, got {np.degrees(theta_i):g}")
    if scale not in SCALES:
        raise ConfigError(f"scale must be one of {', '.join(SCALES)}")
    if int(samples) < 2 or int(decades) < 1 or int(size) < 64:
        raise ConfigError("polar plot needs samples >= 2, decades >= 1 and size >= 64")
    fn = _evaluator(brdf, interpolation)
    theta_o = ((np.arange(samples) + 0.5) / samples - 0.5) * np.pi
    values = fn(*incidence_plane(theta_i, theta_o))
    radius, rings = _radial(values, scale, int(decades))
    image = _draw_polar(theta_i, theta_o, radius, rings, f"{scale} scale", int(size))
    return PolarPlot(theta_i, theta_o, values, scale, image)


def _radial(values: np.ndarray, scale: str, decades: int) -> tuple[np.ndarray, list]:
    """Radius in [0, 1] (NaN kept) of each value, and the rings as (radius, label)."""
    finite = values[np.isfinite(values)]
    top = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
    if scale == "linear":
        rings = [(q, f"{q * top:.3g}") for q in (0.25, 0.5, 0.75, 1.0)]
        return np.clip(values / top, 0.0, 1.0), rings
    high = np.ceil(np.log10(top))  # rings fall on whole decades
    low = high - decades
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (np.log10(np.where(values > 0, values, 10.0**low)) - low) / decades
    r = np.where(np.isnan(values), np.nan, np.clip(r, 0.0, 1.0))
    rings = [(k / decades, f"1e{int(low) + k}") for k in range(1, decades + 1)]
    return r, rings


_INK = (70, 70, 70)
_GRID = (215, 215, 215)
_CURVES = ((215, 40, 40), (40, 160, 40), (40, 70, 230))  # R, G, B channels in their colours


def _draw_polar(
    theta_i: float, theta_o: np.ndarray, radius: np.ndarray, rings: list, note: str, size: int
) -> np.ndarray:
    """Draw the curves (radius (n, 3) in [0, 1]) on a half-disk plot, RGB uint8."""
    w, h = size, round(size * 0.6)
    img = np.full((h, w, 3), 255, dtype=np.uint8)
    cx, cy, big = w / 2, h - 0.07 * w, 0.42 * w
    font, fs, lw = cv2.FONT_HERSHEY_SIMPLEX, size / 1000, max(1, size // 400)

    def at(r: np.ndarray, a: np.ndarray) -> np.ndarray:
        # Plot position of radius r (fraction of ``big``) at signed angle a from the normal.
        return np.stack([cx + big * r * np.sin(a), cy - big * r * np.cos(a)], axis=-1)

    def pt(p: np.ndarray) -> tuple[int, int]:
        return round(float(p[0])), round(float(p[1]))

    def label(text: str, x: float, y: float, scale: float = 0.8) -> None:
        # Centred on (x, y), so labels sit where they belong at any image size.
        (tw, th), _ = cv2.getTextSize(text, font, fs * scale, 1)
        org = (round(x - tw / 2), round(y + th / 2))
        cv2.putText(img, text, org, font, fs * scale, _INK, 1, cv2.LINE_AA)

    centre = pt(np.array([cx, cy]))
    for r, text in rings:
        rad = round(big * r)
        cv2.ellipse(img, centre, (rad, rad), 0, 180, 360, _GRID, 1, cv2.LINE_AA)
        label(text, cx + rad, cy + 0.035 * w)  # below the horizon, under the ring
    for deg in range(-90, 91, 30):
        a = np.radians(deg)
        cv2.line(img, centre, pt(at(1.0, a)), _GRID, 1, cv2.LINE_AA)
        label(str(deg), *at(1.1, a))
    cv2.arrowedLine(img, pt(at(1.0, -theta_i)), centre, _INK, lw, cv2.LINE_AA, tipLength=0.04)
    lx, ly = at(0.8, -theta_i)
    label("light", lx - 0.06 * w, ly)
    for channel, colour in enumerate(_CURVES):
        xy = at(radius[:, channel], theta_o)
        for run in _finite_runs(xy):
            pts = np.round(run * 16).astype(np.int32)  # 4 bits of sub-pixel precision
            cv2.polylines(img, [pts], False, colour, lw, cv2.LINE_AA, shift=4)
    title = f"theta_i = {np.degrees(theta_i):.0f} deg   BRDF 1/sr, {note}   theta_o in deg"
    cv2.putText(img, title, (int(0.02 * w), int(0.05 * w)), font, fs, _INK, 1, cv2.LINE_AA)
    return img


def _finite_runs(xy: np.ndarray) -> list[np.ndarray]:
    """Split points (n, 2) into runs without NaN, so gaps in the data stay gaps."""
    ok = np.all(np.isfinite(xy), axis=1)
    edges = np.flatnonzero(np.diff(np.r_[False, ok, False].astype(np.int8)))
    return [xy[a:b] for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a >= 2]


# -- display ------------------------------------------------------------------------------------


def auto_exposure(img: np.ndarray, *, percentile: float = 99.0) -> float:
    """The exposure that maps the ``percentile`` of lit pixels' brightest channel to 1.

    Black and non-finite pixels (background, unmeasured bins) are left out; 1 if none remain.
    """
    peak = np.max(np.asarray(img, dtype=np.float64)[..., :3], axis=-1)
    lit = peak[np.isfinite(peak) & (peak > 0)]
    return 1.0 / float(np.percentile(lit, percentile)) if lit.size else 1.0


def log_compress(img: np.ndarray, *, percentile: float = 5.0) -> np.ndarray:
    """``log(1 + f / f_ref)``, f_ref a low percentile of the positive values, for images
    whose range spans decades (a specular slice: a peak of 10³ 1/sr over a 10⁻² body).

    Parameters
    ----------
    img : ndarray, any shape, linear values (NaN allowed, kept)
    """
    positive = img[np.isfinite(img) & (img > 0)]
    if positive.size == 0:
        return img
    ref = float(np.percentile(positive, percentile))
    return np.log1p(np.clip(img, 0.0, None) / ref)


def to_srgb8(
    img: np.ndarray, *, exposure: float = 1.0, auto: bool = True, percentile: float = 99.0
) -> np.ndarray:
    """Tone-map linear RGB(A) to 8-bit sRGB: scale, clip to [0, 1], sRGB transfer curve.

    Parameters
    ----------
    img : ndarray, shape (H, W, 3) or (H, W, 4)
        Linear values; NaN and negatives show as black; alpha, if any, is kept.
    exposure : float, keyword-only
        Multiplier, applied on top of the automatic one when ``auto``.
    auto : bool, keyword-only
        Scale by :func:`auto_exposure` first.
    percentile : float, keyword-only
        Of the automatic exposure.

    Returns
    -------
    ndarray, same shape, uint8
    """
    img = np.asarray(img, dtype=np.float64)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ConfigError(f"expected an (H, W, 3) or (H, W, 4) image, got shape {img.shape}")
    scale = exposure * (auto_exposure(img, percentile=percentile) if auto else 1.0)
    with np.errstate(invalid="ignore", over="ignore"):
        x = np.clip(np.nan_to_num(img[..., :3] * scale, nan=0.0), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    channels = [srgb] if img.shape[2] == 3 else [srgb, np.clip(img[..., 3:], 0.0, 1.0)]
    return np.round(np.concatenate(channels, axis=-1) * 255).astype(np.uint8)


def write_png(path: str | os.PathLike, img8: np.ndarray) -> Path:
    """Write an 8- or 16-bit grey, RGB or RGBA image as PNG, atomically.

    Parameters
    ----------
    path : path-like
    img8 : ndarray, shape (H, W), (H, W, 3) or (H, W, 4), uint8 or uint16
        RGB order (converted to OpenCV's BGR here).

    Returns
    -------
    Path

    Raises
    ------
    BrdflabError
        The folder does not exist, or the image cannot be encoded.
    """
    path = Path(path)
    img8 = np.asarray(img8)
    if img8.dtype not in (np.uint8, np.uint16) or img8.ndim not in (2, 3):
        raise BrdflabError(f"{path}: cannot write a {img8.dtype} image of shape {img8.shape}")
    if img8.ndim == 3:
        if img8.shape[2] not in (3, 4):
            raise BrdflabError(f"{path}: cannot write an image with {img8.shape[2]} channels")
        img8 = img8[..., [2, 1, 0, 3][: img8.shape[2]]]
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img8))
    if not ok:
        raise BrdflabError(f"{path}: PNG encoding failed")
    return atomic_write(path, buf.tobytes())
