"""Geometric calibration of the bench from images: sphere outline, arm zero, intrinsics.

Pure numpy/OpenCV and no device I/O: every function takes images (radiance, a raw mosaic or one
channel) and the bench's parts (:mod:`core.acquisition.bench`), and returns numbers with their
residuals. :mod:`core.acquisition.calibration.files` bundles the results
(:class:`~core.acquisition.calibration.files.RigCalibration`) as plain JSON-able data.

Sphere outline
--------------
The rays that graze a sphere form a circular cone around the direction ``ŝ`` to its centre,
of half-angle ``α`` with ``sin α = r / D``. :func:`fit_sphere_outline` back-projects edge
points of the lit disk to unit rays ``x`` and fits ``x·ŝ = cos α`` (a circle on the sphere of
directions), which is exact for an off-axis sphere too, whose outline is an ellipse. It reports
the image of the centre direction (``centre_px``, *not* the ellipse's centre) and the apparent
radius ``radius_px = √(fx·fy)·tan α`` (the outline's radius when the sphere is on the axis).

Edge points are the midpoints between 4-neighbour pixel centres of which one is inside the
lit disk and the other outside (beyond a threshold above a robust background estimate);
on a disk sampled at pixel centres their quantisation averages out around the outline. The
fit is RANSAC (three rays define a cone) then Huber-weighted Gauss–Newton on the inliers, so
the terminator of a part-lit disk, holes and highlight-saturated pixels (NaN counts as bright)
are rejected as inner points.

Arm zero
--------
At the peak of the specular highlight the normal is (nearly) the half-vector between the
directions to the camera and to the light, so the light lies along the mirror reflection of
the view ray there. :func:`fit_arm_zero` fits the arm's zero offset (and the tilt of its
axis, when the arm angles condition it) so that the modelled light positions lie on those
reflected rays. The peak of a rough lobe is shifted off the mirror point by ``cos θi`` and
the Fresnel and shadowing terms; calibrate with a glossy sphere (a mirror ball).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import cv2
import numpy as np

from core.acquisition.bench import LightArm, PinholeCamera, Sphere

# ---------------------------------------------------------------------------------------------
# Sphere outline


class OutlineFit(NamedTuple):
    """Result of :func:`fit_sphere_outline`.

    Attributes
    ----------
    centre_px : ndarray, shape (2,)
        Image ``(u, v)`` of the direction to the sphere centre.
    radius_px : float
        Apparent radius ``√(fx·fy)·tan α``.
    residual_px : float
        RMS distance of the inlier edge points from the fitted outline, pixels.
    """

    centre_px: np.ndarray
    radius_px: float
    residual_px: float


def _scalar_image(image: np.ndarray, channel: int | None) -> np.ndarray:
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3:
        # Green by default: its two photosites straddle a binned pixel's centre.
        img = img[..., 1 if channel is None else channel] if channel != -1 else img.sum(-1)
    if img.ndim != 2:
        raise ValueError(f"expected an (H, W) or (H, W, C) image, got shape {img.shape}")
    return img


def _robust_levels(img: np.ndarray) -> tuple[float, float]:
    """Background level and its noise (median and MAD of the darker half of the frame)."""
    finite = img[np.isfinite(img)]
    if finite.size == 0:
        raise ValueError("the image has no finite pixels")
    median = float(np.median(finite))
    dark = finite[finite <= median]
    bg = float(np.median(dark))
    sigma = 1.4826 * float(np.median(np.abs(dark - bg)))
    return bg, sigma


def disk_mask(
    image: np.ndarray,
    *,
    channel: int | None = None,
    nsigma: float = 6.0,
    level: float = 1e-3,
) -> np.ndarray:
    """Pixels of the largest bright blob with its holes filled, (H, W) bool.

    The threshold is ``bg + max(nsigma·σ, level·(fg − bg))`` with ``bg, σ`` the background's
    median and MAD and ``fg`` the median of the pixels above ``bg + nsigma·σ``. NaN
    (saturated) pixels count as bright.
    """
    img = _scalar_image(image, channel)
    bg, sigma = _robust_levels(img)
    filled = np.where(np.isfinite(img), img, np.inf)
    above = filled > bg + nsigma * sigma
    if not above.any():
        raise ValueError("no pixel stands out of the background: is the sphere lit?")
    fg = float(np.median(np.where(np.isfinite(filled[above]), filled[above], img[above].max())))
    if not np.isfinite(fg):
        fg = bg + 1.0
    threshold = bg + max(nsigma * sigma, level * (fg - bg))
    bright = (filled > threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=4)
    if n < 2:
        raise ValueError("no bright blob found")
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    blob = labels == largest
    # Fill holes: everything not connected to the frame's border through non-blob pixels.
    out = (~blob).astype(np.uint8)
    n, labels = cv2.connectedComponents(out, connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    exterior = np.isin(labels, border[border > 0]) & (out > 0)
    return ~exterior


def outline_points(mask: np.ndarray) -> np.ndarray:
    """Midpoints ``(u, v)`` (N, 2) between 4-neighbour inside/outside pixel centres."""
    m = np.asarray(mask, dtype=bool)
    pts = []
    dif = m[:, 1:] != m[:, :-1]  # horizontal pairs (col, col+1)
    r, c = np.nonzero(dif)
    pts.append(np.stack([c + 0.5, r.astype(float)], axis=1))
    dif = m[1:, :] != m[:-1, :]  # vertical pairs
    r, c = np.nonzero(dif)
    pts.append(np.stack([c.astype(float), r + 0.5], axis=1))
    return np.concatenate(pts)


def _camera_rays(camera: PinholeCamera, uv: np.ndarray) -> np.ndarray:
    """Unit rays in the camera frame (N, 3)."""
    d = np.stack(
        [(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy, np.ones(len(uv))],
        axis=1,
    )
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _cone_from_three(x: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Axis and cos α of the circular cone through three unit rays."""
    n = np.cross(x[1] - x[0], x[2] - x[0])
    norm = np.linalg.norm(n)
    if norm < 1e-15:
        return None
    n /= norm
    if n @ x.mean(axis=0) < 0:
        n = -n
    return n, float(n @ x[0])


def _cone_residuals(x: np.ndarray, axis: np.ndarray, cos_a: float) -> np.ndarray:
    """Angular distance (rad) of rays from the cone surface."""
    return np.arccos(np.clip(x @ axis, -1.0, 1.0)) - np.arccos(np.clip(cos_a, -1.0, 1.0))


def fit_sphere_outline(
    image: np.ndarray,
    camera: PinholeCamera,
    *,
    channel: int | None = None,
    nsigma: float = 6.0,
    level: float = 1e-3,
    inlier_px: float = 1.0,
    ransac_iterations: int = 300,
    seed: int = 0,
    inner_px: float = 0.25,
) -> OutlineFit:
    """Sub-pixel sphere outline from one image of the lit sphere.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        Linear radiance (or a raw mosaic) on ``camera``'s pixel grid; NaN = saturated.
    camera : PinholeCamera
        Intrinsics of that grid (undistorted).
    channel : int, keyword-only
        Channel of a colour image to use; ``-1``: their sum. Default for an RGB image: the
        mean of the red and the blue fit (see the code's note on binned Bayer images).
    nsigma, level : float, keyword-only
        Threshold above the background (see :func:`disk_mask`).
    inlier_px : float, keyword-only
        RANSAC inlier distance.
    ransac_iterations, seed : int, keyword-only
        RANSAC effort and its (deterministic) sampling seed.
    inner_px : float, keyword-only
        Arcs whose running-median residual lies more than this inside the outline are
        dropped (the terminator of a part-lit disk).

    Returns
    -------
    OutlineFit
        ``(centre_px, radius_px, residual_px)``; see the module notes.

    Raises
    ------
    ValueError
        No disk, or too few edge points to fit.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3 and channel is None and img.shape[-1] == 3:
        # A 2×2-binned Bayer image: red and blue are samples offset by ∓¼ pixel in both
        # axes (green averages two), so the mean of their fits is centred.
        fits = [
            fit_sphere_outline(
                img[..., c], camera, nsigma=nsigma, level=level, inlier_px=inlier_px,
                ransac_iterations=ransac_iterations, seed=seed, inner_px=inner_px,
            )
            for c in (0, 2)
        ]  # fmt: skip
        return OutlineFit(
            0.5 * (fits[0].centre_px + fits[1].centre_px),
            0.5 * (fits[0].radius_px + fits[1].radius_px),
            max(fits[0].residual_px, fits[1].residual_px),
        )
    img = _scalar_image(img, channel)
    if img.shape != (camera.height, camera.width):
        raise ValueError(
            f"image is {img.shape[1]}×{img.shape[0]}, camera {camera.width}×{camera.height}"
        )
    x = _camera_rays(camera, _edge_points(disk_mask(img, nsigma=nsigma, level=level), camera))
    f = float(np.sqrt(camera.fx * camera.fy))
    axis, cos_a = _ransac_cone(x, inlier_px / f, ransac_iterations, seed)
    axis, alpha, inl = _refine_outline(x, axis, cos_a, f, inlier_px=inlier_px, inner_px=inner_px)
    res = _cone_residuals(x[inl], axis, np.cos(alpha)) * f
    centre = np.array(
        [camera.fx * axis[0] / axis[2] + camera.cx, camera.fy * axis[1] / axis[2] + camera.cy]
    )
    return OutlineFit(centre, f * float(np.tan(alpha)), float(np.sqrt(np.mean(res**2))))


def _edge_points(mask: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """The disk's outline points ``(u, v)``, without those against the frame's border."""
    uv = outline_points(mask)
    # Edges against the frame's border are not the sphere's.
    keep = (uv[:, 0] > 0.5) & (uv[:, 0] < camera.width - 1.5)
    keep &= (uv[:, 1] > 0.5) & (uv[:, 1] < camera.height - 1.5)
    uv = uv[keep]
    if len(uv) < 12:
        raise ValueError(f"only {len(uv)} outline points: the sphere is too small or cut off")
    return uv


def _ransac_cone(x: np.ndarray, tol: float, iterations: int, seed: int) -> tuple[np.ndarray, float]:
    """The cone (axis, cos α) through three of the rays ``x`` that most rays lie within
    ``tol`` (radians) of."""
    rng = np.random.default_rng(seed)
    best, best_count = None, -1
    for _ in range(int(iterations)):
        cone = _cone_from_three(x[rng.choice(len(x), 3, replace=False)])
        if cone is None:
            continue
        count = int(np.count_nonzero(np.abs(_cone_residuals(x, *cone)) < tol))
        if count > best_count:
            best, best_count = cone, count
    if best is None:
        raise ValueError("outline points are degenerate (collinear)")
    return best


def _refine_outline(
    x: np.ndarray, axis: np.ndarray, cos_a: float, f: float, *, inlier_px: float, inner_px: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """Refine the RANSAC cone on its inliers, dropping inner arcs, until the inliers settle;
    returns ``(axis, α, inliers)``."""
    alpha = float(np.arccos(cos_a))
    tol = inlier_px / f
    inl = np.abs(_cone_residuals(x, axis, cos_a)) < 3 * tol
    for _ in range(4):
        axis, alpha = _refine_cone(x[inl], axis, alpha, f)
        res = _cone_residuals(x, axis, np.cos(alpha)) * f
        new = (np.abs(res) < 3 * inlier_px) & ~_inner_arcs(x, axis, res, inner_px)
        if np.array_equal(new, inl):
            break
        inl = new
    return axis, alpha, inl


def _tangent_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _refine_cone(
    x: np.ndarray, axis: np.ndarray, alpha: float, f: float
) -> tuple[np.ndarray, float]:
    """Huber-weighted Gauss–Newton for the cone through unit rays ``x``."""
    for _ in range(30):
        c = np.clip(x @ axis, -1.0, 1.0)
        res = np.arccos(c) - alpha
        e1, e2 = _tangent_basis(axis)
        s = np.maximum(np.sqrt(1 - c * c), 1e-12)
        jac = np.stack([-(x @ e1) / s, -(x @ e2) / s, -np.ones(len(x))], axis=1)
        scale = 1.4826 * np.median(np.abs(res)) + 1e-3 / f
        sw = np.sqrt(np.minimum(1.0, 1.345 * scale / np.maximum(np.abs(res), 1e-18)))
        step = np.linalg.lstsq(jac * sw[:, None], -res * sw, rcond=None)[0]
        axis = axis + step[0] * e1 + step[1] * e2
        axis = axis / np.linalg.norm(axis)
        alpha += float(step[2])
        if np.max(np.abs(step)) < 1e-13:
            break
    return axis, alpha


def _inner_arcs(x: np.ndarray, axis: np.ndarray, res_px: np.ndarray, inner_px: float) -> np.ndarray:
    """Points on arcs that run systematically inside the outline (a terminator, a shadow).

    Around the outline the residuals of a true edge scatter about zero; a running median
    below ``−inner_px`` marks an inner arc, which is widened by the window on both sides.
    """
    e1, e2 = _tangent_basis(axis)
    order = np.argsort(np.arctan2(x @ e2, x @ e1))
    n = len(x)
    half = max(3, n // 80)
    ring = np.concatenate([res_px[order][-half:], res_px[order], res_px[order][:half]])
    windows = np.lib.stride_tricks.sliding_window_view(ring, 2 * half + 1)
    inner_sorted = np.median(windows, axis=1) < -inner_px
    # widen by the window
    ring_mask = np.concatenate([inner_sorted[-half:], inner_sorted, inner_sorted[:half]])
    widened = np.lib.stride_tricks.sliding_window_view(ring_mask, 2 * half + 1).any(axis=1)
    out = np.zeros(n, dtype=bool)
    out[order] = widened
    return out


def sphere_from_outline(
    camera: PinholeCamera, centre_px: Sequence[float], radius_px: float, radius_mm: float
) -> Sphere:
    """The sphere (world mm) whose outline :func:`fit_sphere_outline` measured.

    The distance follows from the apparent angular radius: ``D = r / sin α`` with
    ``tan α = radius_px / √(fx·fy)``.
    """
    if not (radius_px > 0 and radius_mm > 0):
        raise ValueError("radii must be positive")
    alpha = np.arctan(float(radius_px) / np.sqrt(camera.fx * camera.fy))
    direction = camera.rays(np.asarray(centre_px, dtype=float)[None])[0]
    return Sphere(camera.centre + direction * (radius_mm / np.sin(alpha)), radius_mm)


# ---------------------------------------------------------------------------------------------
# Specular highlight and the arm's zero


def find_highlight(
    image: np.ndarray,
    sphere_px: tuple[Sequence[float], float] | OutlineFit,
    *,
    fraction: float = 0.5,
    inside: float = 0.95,
) -> np.ndarray:
    """Sub-pixel centroid ``(u, v)`` of the brightest blob inside the sphere's disk.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
        Linear radiance; channels are summed; NaN (saturated) is brightest.
    sphere_px : (centre_px, radius_px)
        The disk, e.g. an :class:`OutlineFit`.
    fraction : float, keyword-only
        The blob is the connected region above ``fraction`` of the peak around it; its
        pixels weigh ``value − fraction·peak`` (saturated pixels weigh the most).
    inside : float, keyword-only
        Only pixels within ``inside·radius`` of the centre are searched.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3:
        img = img.sum(axis=-1)
    centre, radius = np.asarray(sphere_px[0], dtype=float), float(sphere_px[1])
    rows, cols = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    disk = (cols - centre[0]) ** 2 + (rows - centre[1]) ** 2 <= (inside * radius) ** 2
    finite_max = np.nanmax(np.where(disk, img, np.nan)) if np.any(disk) else np.nan
    if not np.isfinite(finite_max):
        raise ValueError("no finite pixel inside the disk")
    sat = disk & np.isnan(img)
    peak = finite_max
    values = np.where(sat, 2 * peak, np.where(disk & np.isfinite(img), img, 0.0))
    r0, c0 = np.unravel_index(int(np.argmax(values)), values.shape)
    above = (values > fraction * peak).astype(np.uint8)
    _, labels = cv2.connectedComponents(above, connectivity=8)
    blob = labels == labels[r0, c0]
    w = np.where(blob, values - fraction * peak, 0.0)
    total = w.sum()
    return np.array([(w * cols).sum() / total, (w * rows).sum() / total])


def mirror_light_directions(
    highlights_px: np.ndarray, camera: PinholeCamera, sphere: Sphere
) -> tuple[np.ndarray, np.ndarray]:
    """Surface points (N, 3) and unit reflected view directions (N, 3) at highlight pixels.

    Raises
    ------
    ValueError
        A highlight pixel's ray misses the sphere.
    """
    d = camera.rays(np.atleast_2d(np.asarray(highlights_px, dtype=float)))
    oc = camera.centre - sphere.centre
    b = d @ oc
    disc = b * b - (oc @ oc - sphere.radius**2)
    if np.any(disc < 0):
        raise ValueError("a highlight lies outside the sphere's outline")
    t = -b - np.sqrt(disc)
    p = camera.centre + d * t[:, None]
    n = (p - sphere.centre) / sphere.radius
    v = -d
    refl = 2 * np.sum(n * v, axis=1, keepdims=True) * n - v
    return p, refl / np.linalg.norm(refl, axis=1, keepdims=True)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def adjusted_arm(
    arm: LightArm, zero_offset_deg: float, tilt_deg: Sequence[float] = (0.0, 0.0)
) -> LightArm:
    """The arm with its zero turned by ``zero_offset_deg`` and its axis tilted.

    ``light(θ) = nominal light(θ + zero_offset)`` before the tilt; ``tilt_deg = (tx, tz)``
    then turns the axis and the zero direction about the world x axis by ``tx`` and the
    world z axis (the nominal optical axis) by ``tz``, about the pivot.
    """
    off = np.deg2rad(float(zero_offset_deg))
    zero = np.cos(off) * arm.zero + np.sin(off) * np.cross(arm.axis, arm.zero)
    tx, tz = np.deg2rad(np.asarray(tilt_deg, dtype=float))
    tilt = _rot(np.array([0.0, 0.0, 1.0]), tz) @ _rot(np.array([1.0, 0.0, 0.0]), tx)
    return dataclasses.replace(arm, axis=tilt @ arm.axis, zero=tilt @ zero)


class ArmFit(NamedTuple):
    """Result of :func:`fit_arm_zero`.

    Attributes
    ----------
    zero_offset_deg : float
        Add to the nominal arm angle: the light stands at ``nominal(θ + offset)``.
    tilt_deg : tuple of float
        ``(tx, tz)`` of :func:`adjusted_arm`; ``(0, 0)`` when not fitted.
    residual_deg : float
        RMS angle between each reflected view ray and the direction to the fitted light.
    """

    zero_offset_deg: float
    tilt_deg: tuple[float, float]
    residual_deg: float


def fit_arm_zero(
    highlights_px: np.ndarray,
    angles_deg: Sequence[float],
    camera: PinholeCamera,
    sphere: Sphere,
    arm: LightArm,
    *,
    fit_tilt: bool | None = None,
    min_singular: float = 0.05,
) -> ArmFit:
    """Zero offset (and axis tilt) of the arm from highlight pixels at several arm angles.

    Parameters
    ----------
    highlights_px : ndarray, shape (N, 2)
        Highlight centroids, e.g. from :func:`find_highlight`.
    angles_deg : sequence of float, length N
        The arm angles the turntable reported for those images.
    camera, sphere, arm : the calibrated camera and sphere, and the nominal arm.
    fit_tilt : bool, keyword-only
        Fit the axis tilt too; default (None): when the normal equations condition it
        (each tilt's normalised singular value above ``min_singular``).

    Returns
    -------
    ArmFit
    """
    hl = np.atleast_2d(np.asarray(highlights_px, dtype=float))
    ang = np.asarray(angles_deg, dtype=float)
    if len(hl) != len(ang) or len(ang) < 2:
        raise ValueError("need one highlight per arm angle, at least two angles")
    points, observed = mirror_light_directions(hl, camera, sphere)

    def residuals(params: np.ndarray) -> np.ndarray:
        a = adjusted_arm(arm, params[0], (params[1], params[2]))
        to_light = a.light_position(ang) - points
        pred = to_light / np.linalg.norm(to_light, axis=1, keepdims=True)
        return np.degrees(np.cross(observed, pred)).ravel()

    def jacobian(params: np.ndarray, free: np.ndarray) -> np.ndarray:
        cols = []
        for i in np.flatnonzero(free):
            h = np.zeros(3)
            h[i] = 1e-4
            cols.append((residuals(params + h) - residuals(params - h)) / 2e-4)
        return np.stack(cols, axis=1)

    params = np.zeros(3)
    free = np.array([True, True, True])
    if fit_tilt is None:
        jac = jacobian(params, free)
        sv = np.linalg.svd(jac / np.linalg.norm(jac[:, :1]), compute_uv=False)
        fit_tilt = bool(len(ang) >= 3 and sv.min() > min_singular)
    if not fit_tilt:
        free = np.array([True, False, False])
    for _ in range(50):
        r = residuals(params)
        jac = jacobian(params, free)
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        params[free] += step
        if np.max(np.abs(step)) < 1e-10:
            break
    r = residuals(params).reshape(-1, 3)
    rms = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    return ArmFit(float(params[0]), (float(params[1]), float(params[2])), rms)


# ---------------------------------------------------------------------------------------------
# Intrinsics from ChArUco views


class IntrinsicsFit(NamedTuple):
    """Result of :func:`intrinsics_from_charuco` (OpenCV's model and distortion order)."""

    fx: float
    fy: float
    cx: float
    cy: float
    dist: np.ndarray
    rms_px: float


def _to_uint8(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype == np.uint8:
        return img
    img = np.nan_to_num(np.asarray(img, dtype=np.float64), nan=np.nanmax(img))
    lo, hi = np.percentile(img, [0.5, 99.5])
    return np.clip((img - lo) / max(hi - lo, 1e-12) * 255, 0, 255).astype(np.uint8)


def detect_charuco(
    image: np.ndarray, board: cv2.aruco.CharucoBoard
) -> tuple[np.ndarray, np.ndarray] | None:
    """Chessboard corners ``(u, v)`` (N, 2) and their ids (N,), or None if none found."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = img.sum(axis=-1)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(_to_uint8(img))
    if ids is None or len(ids) < 4:
        return None
    return corners.reshape(-1, 2).astype(np.float64), ids.ravel().astype(np.int64)


def intrinsics_from_charuco(
    images: Sequence[np.ndarray],
    board: cv2.aruco.CharucoBoard,
    *,
    flags: int = cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3,
    guess: PinholeCamera | None = None,
    min_corners: int = 6,
) -> IntrinsicsFit:
    """Camera intrinsics from views of a ChArUco board (``cv2.calibrateCamera``).

    Parameters
    ----------
    images : sequence of ndarray, shape (H, W)
        Views (any dtype; floats are scaled to 8 bits from their 0.5–99.5 percentiles).
    board : cv2.aruco.CharucoBoard
    flags : int, keyword-only
        OpenCV calibration flags (default: radial k1, k2 only).
    guess : PinholeCamera, keyword-only
        Initial intrinsics (adds ``CALIB_USE_INTRINSIC_GUESS``).
    min_corners : int, keyword-only
        Views with fewer detected corners are skipped.

    Notes
    -----
    A long focal length (narrow field, like the simulated rig's fx = 8000 px at 320 px
    width) leaves the focal length and the principal point poorly separated from the board's
    pose: the fit still reprojects the corners well but fx and (cx, cy) wander. Calibrate
    intrinsics with views that tilt the board strongly, or fix what the lens data sheet gives.
    """
    obj_pts, img_pts, size = [], [], None
    for image in images:
        img = np.asarray(image)
        size = (img.shape[1], img.shape[0])
        found = detect_charuco(img, board)
        if found is None or len(found[1]) < min_corners:
            continue
        corners, ids = found
        obj, imgp = board.matchImagePoints(corners.reshape(-1, 1, 2).astype(np.float32), ids)
        obj_pts.append(obj.astype(np.float32))
        img_pts.append(imgp.astype(np.float32))
    if len(obj_pts) < 3 or size is None:
        raise ValueError(f"the board was found in {len(obj_pts)} views; need at least 3")
    k0 = guess.matrix if guess is not None else None
    if guess is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    rms, k, dist, _, _ = cv2.calibrateCamera(obj_pts, img_pts, size, k0, None, flags=flags)
    return IntrinsicsFit(
        float(k[0, 0]),
        float(k[1, 1]),
        float(k[0, 2]),
        float(k[1, 2]),
        np.asarray(dist, dtype=np.float64).ravel(),
        float(rms),
    )
