"""Geometry of the measurement bench: a pinhole camera, the sphere, and the light on its arm.

Pure numpy, shared by the simulated camera (which renders the bench) and the acquisition
pipeline (which inverts the rendering: pixel radiance back to BRDF values).

Conventions
-----------
- Lengths in millimetres, angles in radians unless a name says ``_deg``.
- The camera follows OpenCV: camera frame x right, y down, z forward (into the scene);
  a pose maps world to camera, ``x_cam = R @ x_world + t``; pixel ``(col, row)`` has its
  centre at image coordinates ``(u, v) = (col, row)``, so ``u = fx·x/z + cx``.
- Lens distortion is not modelled here: undistort images (or pixel coordinates) first.
- Local shading frames have z along the surface normal; their tangents come from the
  branchless orthonormal basis of Duff et al. (2017), a smooth function of the normal
  except at n = (0, 0, −1), which is all an isotropic BRDF needs.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

#: Points :meth:`LightArm.light_points` spreads over a light of finite size.
LIGHT_SAMPLES = 16

# ---------------------------------------------------------------------------------------------
# Small vector helpers


def _vec3(value: object, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be 3 finite numbers, got {value!r}")
    return arr


def _unit(value: object, what: str) -> np.ndarray:
    arr = _vec3(value, what)
    norm = np.linalg.norm(arr)
    if norm == 0.0:
        raise ValueError(f"{what} must be a non-zero vector")
    return arr / norm


def _normalize_rows(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=np.float64)
    arr.setflags(write=False)
    return arr


# ---------------------------------------------------------------------------------------------
# The bench's parts


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """A distortion-free pinhole camera with a pose.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (OpenCV convention: pixel centres at integer coordinates).
    width, height : int
        Image size in pixels.
    rotation : ndarray, shape (3, 3)
        World-to-camera rotation ``R`` (orthonormal, det +1). Default: identity.
    translation : ndarray, shape (3,)
        World-to-camera translation ``t`` in mm. Default: zero (camera at the world origin).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    rotation: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__
    translation: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if int(self.width) < 1 or int(self.height) < 1:
            raise ValueError(f"image size must be positive, got {self.width}×{self.height}")
        rot = np.eye(3) if self.rotation is None else np.asarray(self.rotation, dtype=float)
        if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9):
            raise ValueError("rotation must be an orthonormal 3×3 matrix")
        if np.linalg.det(rot) < 0:
            raise ValueError("rotation must be a proper rotation (det +1), not a reflection")
        trans = np.zeros(3) if self.translation is None else _vec3(self.translation, "translation")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "rotation", _frozen(rot))
        object.__setattr__(self, "translation", _frozen(trans))

    @classmethod
    def look_at(
        cls,
        eye: object,
        target: object,
        *,
        up: object = (0.0, -1.0, 0.0),
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
    ) -> PinholeCamera:
        """A camera at ``eye`` (mm, world) whose optical axis points at ``target``.

        ``up`` is the world direction that should appear upwards in the image (towards
        row 0); it must not be parallel to the viewing direction.
        """
        eye_w = _vec3(eye, "eye")
        z = _unit(np.asarray(target, dtype=float) - eye_w, "target - eye")
        up_w = _unit(up, "up")
        # Image rows grow downwards, so the camera's y axis is "down" = −up, made ⟂ to z.
        x = np.cross(z, -up_w)
        if np.linalg.norm(x) < 1e-12:
            raise ValueError("up must not be parallel to the viewing direction")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        rot = np.stack([x, y, z])
        return cls(fx, fy, cx, cy, width, height, rot, -rot @ eye_w)

    @property
    def matrix(self) -> np.ndarray:
        """The intrinsic matrix ``K``, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def centre(self) -> np.ndarray:
        """The camera centre in world coordinates (mm), shape (3,): ``−Rᵀ t``."""
        return -self.rotation.T @ self.translation

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) in mm to the camera frame (N, 3)."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def project(self, points: np.ndarray) -> np.ndarray:
        """Image coordinates (N, 2) ``(u, v)`` of world points (N, 3); NaN behind the camera."""
        pc = self.to_camera(np.atleast_2d(points))
        z = np.where(pc[:, 2] > 0, pc[:, 2], np.nan)
        return np.stack([self.fx * pc[:, 0] / z + self.cx, self.fy * pc[:, 1] / z + self.cy], 1)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit world directions (N, 3) of the rays through image coordinates ``uv`` (N, 2)."""
        uv = np.atleast_2d(np.asarray(uv, dtype=float))
        d_cam = np.stack(
            [(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy, np.ones(len(uv))],
            axis=1,
        )
        return _normalize_rows(d_cam @ self.rotation)  # Rᵀ d for each row

    def all_pixels(self) -> np.ndarray:
        """Every pixel ``(col, row)`` of the image, row-major, shape (width·height, 2) int."""
        rows, cols = np.mgrid[0 : self.height, 0 : self.width]
        return np.stack([cols.ravel(), rows.ravel()], axis=1)


@dataclass(frozen=True, eq=False)
class Sphere:
    """A sphere in world coordinates.

    Parameters
    ----------
    centre : ndarray, shape (3,)
        Centre in mm.
    radius : float
        Radius in mm.
    """

    centre: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"sphere radius must be positive, got {self.radius}")
        object.__setattr__(self, "centre", _frozen(_vec3(self.centre, "sphere centre")))
        object.__setattr__(self, "radius", float(self.radius))


@dataclass(frozen=True, eq=False)
class LightArm:
    """A light on an arm that turns about an axis through ``pivot``.

    Parameters
    ----------
    radius : float
        Distance of the light from the rotation axis, mm.
    axis : ndarray, shape (3,)
        Rotation axis (normalised on construction). Positive angles turn right-handed
        about it.
    zero : ndarray, shape (3,)
        Direction from the pivot to the light at arm angle 0; its component along
        ``axis`` is removed, so it only has to be not parallel to the axis.
    pivot : ndarray, shape (3,)
        A point on the rotation axis (normally the sphere centre), mm. The light moves in
        the plane through the pivot perpendicular to the axis.
    diameter : float
        The light's emitting disk, facing the pivot, mm (0: a point). The measurement's
        geometry is the disk's centre; only near the specular peak, where the BRDF changes
        within the light's extent, does the disk count (:meth:`light_points`).
    """

    radius: float
    axis: np.ndarray
    zero: np.ndarray
    pivot: np.ndarray
    diameter: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"arm radius must be positive, got {self.radius}")
        axis = _unit(self.axis, "arm axis")
        zero = _vec3(self.zero, "arm zero direction")
        zero = zero - axis * (zero @ axis)
        if np.linalg.norm(zero) < 1e-9 * max(1.0, float(np.linalg.norm(self.zero))):
            raise ValueError("arm zero direction must not be parallel to the arm axis")
        if not (np.isfinite(self.diameter) and 0 <= self.diameter < self.radius):
            raise ValueError(
                f"light diameter must be within 0 and the arm radius, got {self.diameter}"
            )
        object.__setattr__(self, "radius", float(self.radius))
        object.__setattr__(self, "diameter", float(self.diameter))
        object.__setattr__(self, "axis", _frozen(axis))
        object.__setattr__(self, "zero", _frozen(zero / np.linalg.norm(zero)))
        object.__setattr__(self, "pivot", _frozen(_vec3(self.pivot, "arm pivot")))

    def light_position(self, angle_deg: float | np.ndarray) -> np.ndarray:
        """World position of the light at arm angle(s) in **degrees**.

        Returns
        -------
        ndarray
            Shape (3,) for a scalar angle, (N, 3) for N angles; mm.
        """
        angle = np.deg2rad(np.asarray(angle_deg, dtype=float))
        # Rodrigues with zero ⟂ axis: zero·cos + (axis × zero)·sin.
        side = np.cross(self.axis, self.zero)
        direction = np.multiply.outer(np.cos(angle), self.zero) + np.multiply.outer(
            np.sin(angle), side
        )
        return self.pivot + self.radius * direction

    @property
    def n_light_points(self) -> int:
        """How many points :meth:`light_points` gives by default: 1 for a point light."""
        return LIGHT_SAMPLES if self.diameter > 0 else 1

    def light_points(self, angle_deg: float, samples: int | None = None) -> np.ndarray:
        """Points spread evenly over the light's disk at arm angle ``angle_deg`` (degrees).

        Each stands for an equal part of its area (a sunflower pattern: radii ∝ √((k + ½)/n),
        turned by the golden angle), so a light of intensity I is n point lights of I/n.
        The disk faces the pivot, in the plane of the arm's axis.

        Returns
        -------
        ndarray, shape (n, 3)
            mm; n = ``samples`` (default :attr:`n_light_points`), or 1 (the centre,
            :meth:`light_position`) for a point light.
        """
        samples = self.n_light_points if samples is None else samples
        centre = self.light_position(float(angle_deg))
        if not self.diameter > 0 or samples <= 1:
            return centre[None, :]
        towards = self.pivot - centre
        towards = towards / np.linalg.norm(towards)
        u = self.axis - towards * (self.axis @ towards)
        u = u / np.linalg.norm(u)
        v = np.cross(towards, u)
        k = np.arange(samples) + 0.5
        r = 0.5 * self.diameter * np.sqrt(k / samples)
        phi = k * math.pi * (3.0 - math.sqrt(5.0))
        return centre + np.outer(r * np.cos(phi), u) + np.outer(r * np.sin(phi), v)

    @property
    def half_vector_blur(self) -> float:
        """How far (radians) the light's extent moves the half vector: half its angular radius
        seen from the pivot, atan(d/2R)/2 (0 for a point light)."""
        return 0.5 * math.atan2(0.5 * self.diameter, self.radius)

    def about(self, pivot: np.ndarray) -> LightArm:
        """The same arm (radius, directions, light) pivoting about ``pivot``."""
        return dataclasses.replace(self, pivot=np.asarray(pivot, dtype=float))


@dataclass(frozen=True, eq=False)
class Bench:
    """The whole bench: camera, sample sphere and light arm, in one world frame."""

    camera: PinholeCamera
    sphere: Sphere
    arm: LightArm


def nominal_bench(
    *,
    sphere_diameter_mm: float,
    camera_distance_mm: float,
    light_arm_radius_mm: float,
    light_arm_axis: object,
    light_arm_zero: object = (0.0, 0.0, -1.0),
    light_diameter_mm: float = 0.0,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
) -> Bench:
    """The bench as a rig file describes it, before calibration.

    The world frame is the camera frame: camera at the origin looking along +z, the sphere
    centre on the optical axis at ``camera_distance_mm``, the arm turning about
    ``light_arm_axis`` through the sphere centre. With the default ``light_arm_zero``
    (from the sphere towards the camera) the arm angle is the angle between light and
    camera seen from the sphere centre, when the axis is perpendicular to the view.
    """
    if camera_distance_mm <= sphere_diameter_mm / 2:
        raise ValueError("the camera must be outside the sphere (camera distance > radius)")
    centre = np.array([0.0, 0.0, float(camera_distance_mm)])
    return Bench(
        camera=PinholeCamera(fx, fy, cx, cy, width, height),
        sphere=Sphere(centre, sphere_diameter_mm / 2),
        arm=LightArm(
            light_arm_radius_mm,
            np.asarray(light_arm_axis),
            np.asarray(light_arm_zero),
            centre,
            light_diameter_mm,
        ),
    )


# ---------------------------------------------------------------------------------------------
# Rays and the sphere


class SpherePixels(NamedTuple):
    """Pixels whose centre ray hits the sphere.

    Attributes
    ----------
    pixels : ndarray, shape (N, 2), int
        ``(col, row)`` of each pixel, row-major order.
    points : ndarray, shape (N, 3)
        The nearest hit on the sphere, world mm.
    normals : ndarray, shape (N, 3)
        Outward unit normals there.
    """

    pixels: np.ndarray
    points: np.ndarray
    normals: np.ndarray


def sphere_pixels(camera: PinholeCamera, sphere: Sphere, *, margin: int = 2) -> SpherePixels:
    """Ray–sphere intersection at the centre of every pixel the sphere may cover.

    Only pixels inside the bounding box of the projected outline (padded by ``margin``
    pixels) are traced, so the cost follows the sphere's size, not the image's.

    Parameters
    ----------
    camera : PinholeCamera
    sphere : Sphere
    margin : int, keyword-only
        Padding of the bounding box in pixels (the box is only a shortcut; hits are exact).

    Returns
    -------
    SpherePixels
        ``(pixels, points, normals)``; empty arrays when the sphere is out of view.

    Raises
    ------
    ValueError
        If the camera centre is inside the sphere.
    """
    pixels = _candidate_pixels(camera, sphere, margin)
    hit, points, normals = ray_hits(camera, sphere, pixels.astype(float))
    return SpherePixels(pixels[hit], points, normals)


def ray_hits(
    camera: PinholeCamera, sphere: Sphere, uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray–sphere intersection at any image positions (e.g. points within a pixel).

    Parameters
    ----------
    camera : PinholeCamera
    sphere : Sphere
    uv : ndarray, shape (N, 2), float
        Image coordinates ``(col, row)``, pixel centres at integers.

    Returns
    -------
    hit : ndarray of bool, shape (N,)
    points, normals : ndarray, shape (hit.sum(), 3)
        The nearest hit (world mm) and the outward unit normal there, for the rays that hit.

    Raises
    ------
    ValueError
        If the camera centre is inside the sphere.
    """
    origin = camera.centre
    oc = origin - sphere.centre
    c_term = oc @ oc - sphere.radius**2
    if c_term <= 0:
        raise ValueError("the camera centre is inside the sphere")
    d = camera.rays(np.asarray(uv, dtype=float).reshape(-1, 2))
    b = d @ oc
    disc = b * b - c_term
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(np.where(disc >= 0, disc, np.nan))
    hit = (disc >= 0) & (t > 0)
    points = origin + d[hit] * t[hit, None]
    normals = (points - sphere.centre) / sphere.radius
    return hit, points, _normalize_rows(normals)


def _candidate_pixels(camera: PinholeCamera, sphere: Sphere, margin: int) -> np.ndarray:
    try:
        outline = sphere_outline(camera, sphere, n=256)
    except ValueError:  # the sphere reaches behind the camera: trace every pixel
        return camera.all_pixels()
    # The outline polygon is inscribed in the true ellipse; the margin covers the chords.
    lo = np.floor(outline.min(axis=0)) - margin
    hi = np.ceil(outline.max(axis=0)) + margin
    c0, r0 = (max(0, int(v)) for v in lo)
    c1, r1 = int(min(camera.width - 1, hi[0])), int(min(camera.height - 1, hi[1]))
    if c0 > c1 or r0 > r1:
        return np.empty((0, 2), dtype=np.intp)
    rows, cols = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
    return np.stack([cols.ravel(), rows.ravel()], axis=1)


def sphere_outline(camera: PinholeCamera, sphere: Sphere, *, n: int = 360) -> np.ndarray:
    """Image coordinates of the sphere's silhouette (occluding contour).

    The rays from the camera centre that graze the sphere touch it on a circle; this
    projects ``n`` points of that circle.

    Returns
    -------
    ndarray, shape (n, 2)
        ``(u, v)`` in pixels, in order around the outline.

    Raises
    ------
    ValueError
        If the camera is inside the sphere or part of the contour lies behind the camera
        (the outline is then not a closed ellipse).
    """
    axis = sphere.centre - camera.centre
    dist = np.linalg.norm(axis)
    r = sphere.radius
    if dist <= r:
        raise ValueError("the camera centre is inside the sphere")
    axis = axis / dist
    # The tangent circle: centre at (D − r²/D) along the axis, radius r·√(D² − r²)/D.
    centre = camera.centre + axis * (dist - r * r / dist)
    rho = r * np.sqrt(dist * dist - r * r) / dist
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    circle = centre + rho * (
        np.multiply.outer(np.cos(phi), e1) + np.multiply.outer(np.sin(phi), e2)
    )
    if np.any(camera.to_camera(circle)[:, 2] <= 0):
        raise ValueError("part of the sphere's outline lies behind the camera")
    return camera.project(circle)


def sphere_outline_conic(camera: PinholeCamera, sphere: Sphere) -> np.ndarray:
    """The 3×3 conic ``C`` of the silhouette: ``[u, v, 1] C [u, v, 1]ᵀ = 0`` on the outline.

    Scaled so that the conic is negative inside the silhouette. Calibration fits this
    form to an observed outline to recover the sphere's centre and radius.
    """
    s = camera.to_camera(sphere.centre[None])[0]
    # Rays x inside the tangent cone satisfy (x·s)² ≥ |x|²(|s|² − r²).
    m = (s @ s - sphere.radius**2) * np.eye(3) - np.outer(s, s)
    k_inv = np.linalg.inv(camera.matrix)
    return k_inv.T @ m @ k_inv


# ---------------------------------------------------------------------------------------------
# Local frames, directions, light terms


def tangent_frame(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents ``(t, b)`` (N, 3) with ``(t, b, n)`` right-handed orthonormal.

    Duff et al., "Building an orthonormal basis, revisited" (JCGT 2017): smooth in ``n``
    except at ``n = (0, 0, −1)``.
    """
    n = np.atleast_2d(np.asarray(normals, dtype=float))
    sign = np.where(n[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    bt = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, bt


def to_local(vectors: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """World vectors (N, 3) in each point's local frame (z = normal), shape (N, 3)."""
    t, b = tangent_frame(normals)
    v = np.asarray(vectors, dtype=float)
    return np.stack(
        [np.sum(v * t, axis=1), np.sum(v * b, axis=1), np.sum(v * normals, axis=1)], axis=1
    )


def local_directions(
    points: np.ndarray,
    normals: np.ndarray,
    light_position: np.ndarray,
    camera_centre: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Incident and outgoing unit directions in each point's local frame.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        Surface points, world mm.
    normals : ndarray, shape (N, 3)
        Unit outward normals.
    light_position : ndarray, shape (3,) or (N, 3)
        Point light, world mm.
    camera_centre : ndarray, shape (3,) or (N, 3)
        Camera centre (the viewer), world mm.

    Returns
    -------
    wi, wo : ndarray, shape (N, 3)
        Towards the light and towards the camera, local frame (z = normal); the z
        components are cos θi and cos θo (negative below the horizon).
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    normals = np.atleast_2d(np.asarray(normals, dtype=float))
    wi = _normalize_rows(np.asarray(light_position, dtype=float) - points)
    wo = _normalize_rows(np.asarray(camera_centre, dtype=float) - points)
    return to_local(wi, normals), to_local(wo, normals)


class LightTerms(NamedTuple):
    """What a point light contributes at surface points.

    Attributes
    ----------
    distance : ndarray, shape (N,)
        Light to point, mm.
    cos_theta_i : ndarray, shape (N,)
        Cosine between the normal and the direction to the light (negative: unlit side).
    irradiance : ndarray, shape (N,)
        ``I·max(cos θi, 0)/d²`` for the given intensity ``I`` (intensity units per mm²).
    """

    distance: np.ndarray
    cos_theta_i: np.ndarray
    irradiance: np.ndarray


def light_terms(
    points: np.ndarray,
    normals: np.ndarray,
    light_position: np.ndarray,
    *,
    intensity: float | np.ndarray = 1.0,
) -> LightTerms:
    """Distance, cosine and irradiance of a point light at surface points.

    Parameters
    ----------
    points, normals : ndarray, shape (N, 3)
        Surface points (world mm) and unit normals.
    light_position : ndarray, shape (3,) or (N, 3)
        World mm.
    intensity : float or ndarray, keyword-only
        Radiant intensity ``I`` of the light (any unit per steradian); an array of shape
        (3,) gives per-channel irradiance of shape (N, 3).

    Returns
    -------
    LightTerms
        Irradiance ``E = I·cos θi/d²``, zero where the light is below the horizon. On a
        convex sphere that is the only shadow there is.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    to_light = np.asarray(light_position, dtype=float) - points
    dist = np.linalg.norm(to_light, axis=1)
    cos_i = np.sum(to_light * normals, axis=1) / dist
    falloff = np.maximum(cos_i, 0.0) / (dist * dist)
    intensity = np.asarray(intensity, dtype=float)
    irradiance = (
        falloff * intensity if intensity.ndim == 0 else np.multiply.outer(falloff, intensity)
    )
    return LightTerms(dist, cos_i, irradiance)
