"""Rig configuration in TOML: which driver plays each role, and the geometry of the rig.

A rig file has a ``[rig]`` table (name, description), one table per role — ``turntable``
(the light arm, a rotary axis), ``stage`` (the sample changer, a linear axis, optional) and
``camera`` — each with ``driver = "<name>"`` plus that driver's settings, and a
``[geometry]`` table kept as validated plain data for the engine. Every error names the file
and the key; unknown keys are errors. See ``docs/devices.md`` for every key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from core.acquisition.bench import Bench, nominal_bench
from core.acquisition.binning import BAYER, BinningOptions
from core.errors import ConfigError, FormatError

from . import registry
from .protocols import Clock, SoftLimits
from .settings import Section

ROLES = ("turntable", "stage", "camera")
REQUIRED_ROLES = ("turntable", "camera")
AXIS_ROLES = ("turntable", "stage")


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera intrinsics in pixels, with OpenCV's distortion vector."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Geometry:
    """What the engine needs to know about the rig, before calibration refines it.

    Attributes
    ----------
    sphere_diameter_mm
        Diameter of the sample sphere.
    camera_distance_mm
        Camera centre to sphere centre.
    light_arm_radius_mm
        Light to the arm's rotation axis (the sphere centre).
    light_arm_axis
        Unit vector of the arm's rotation axis in the camera frame (OpenCV: x right, y down,
        z forward).
    exposure_ladder_s
        Exposure times of one HDR bracket, increasing.
    camera
        Nominal intrinsics.
    limits
        Soft limits of each axis role, in its units (degrees, millimetres).
    light_arm_zero
        Unit vector from the sphere centre towards the light at arm angle 0, in the camera
        frame, perpendicular to the axis. Default: towards the camera, so that the arm angle
        is the angle between light and camera seen from the sphere.
    light_diameter_mm
        The light's emitting disk, facing the sphere (0: a point light). Near the specular
        peak a pixel sees the BRDF averaged over the light's extent as well as its own.
    reference_albedo
        Albedo of the white reference sphere (Lambertian), for the radiometric scale.
    stage_sample_mm, stage_reference_mm
        Stage positions that put the sample or the white reference sphere in view (None
        without a stage).
    """

    sphere_diameter_mm: float
    camera_distance_mm: float
    light_arm_radius_mm: float
    light_arm_axis: tuple[float, float, float]
    exposure_ladder_s: tuple[float, ...]
    camera: Intrinsics
    limits: Mapping[str, SoftLimits] = field(default_factory=dict)
    light_arm_zero: tuple[float, float, float] = (0.0, 0.0, -1.0)
    light_diameter_mm: float = 0.0
    reference_albedo: float = 0.99
    stage_sample_mm: float | None = None
    stage_reference_mm: float | None = None

    def bench(self) -> Bench:
        """The nominal bench (:mod:`core.acquisition.bench`): world frame = camera frame, sphere on
        axis."""
        cam = self.camera
        return nominal_bench(
            sphere_diameter_mm=self.sphere_diameter_mm,
            camera_distance_mm=self.camera_distance_mm,
            light_arm_radius_mm=self.light_arm_radius_mm,
            light_arm_axis=self.light_arm_axis,
            light_arm_zero=self.light_arm_zero,
            light_diameter_mm=self.light_diameter_mm,
            fx=cam.fx,
            fy=cam.fy,
            cx=cam.cx,
            cy=cam.cy,
            width=cam.width,
            height=cam.height,
        )


@dataclass(frozen=True)
class RoleConfig:
    """One role: the driver's name and its settings as written (plain data)."""

    role: str
    driver: str
    settings: Mapping[str, Any]


@dataclass(frozen=True)
class RigConfig:
    """A validated rig file."""

    name: str
    description: str
    file: str
    roles: Mapping[str, RoleConfig]
    geometry: Geometry

    def build(self, role: str, *, clock: Clock | None = None) -> Any:
        """A device for ``role`` (not connected). Raises :class:`ConfigError` naming the key."""
        if role not in self.roles:
            raise ConfigError(f"{self.file}: no [{role}] table in this rig")
        rc = self.roles[role]
        factory = registry.load(rc.driver, where=f"{self.file}: {role}.driver")
        sec = Section(rc.settings, file=self.file, path=role)
        kwargs: dict[str, Any] = {"clock": clock, "name": role}
        if role in AXIS_ROLES:
            kwargs["limits"] = self.geometry.limits[role]
        else:  # a camera: the simulated one renders the bench this geometry describes
            kwargs["geometry"] = self.geometry
        return factory(sec, **kwargs)

    def bayer(self) -> str | None:
        """The camera's Bayer pattern when its settings name a known one (``bayer``), else None
        (what :mod:`core.acquisition.pixel_view` models each channel's photosites by)."""
        rc = self.roles.get("camera")
        value = rc.settings.get("bayer") if rc is not None else None
        return value if value in BAYER else None

    def binning(self, plan: Any = None) -> BinningOptions:
        """How a scan of ``plan`` on this rig bins: the plan's grazing limit
        (:meth:`BinningOptions.of_plan`), each colour by its own photosites' irradiance
        (:meth:`bayer`)."""
        return dataclasses.replace(BinningOptions.of_plan(plan), cfa=self.bayer())

    def with_settings(self, role: str, **changes: Any) -> RigConfig:
        """A copy with some of ``role``'s settings replaced (e.g. a simulator's actual port)."""
        rc = self.roles[role]
        roles = dict(self.roles)
        roles[role] = dataclasses.replace(rc, settings={**rc.settings, **changes})
        return dataclasses.replace(self, roles=roles)

    def snapshot(self) -> dict[str, Any]:
        """Plain data for a session file (JSON-able)."""
        geometry = _plain(dataclasses.asdict(self.geometry))
        geometry["limits"] = {r: [lim.low, lim.high] for r, lim in self.geometry.limits.items()}
        return {
            "name": self.name,
            "description": self.description,
            "file": self.file,
            "roles": {r: {"driver": rc.driver, **rc.settings} for r, rc in self.roles.items()},
            "geometry": geometry,
        }


def _plain(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    return obj


#: The shipped rigs whose devices are simulators that brdflab starts itself (``--rig sim``):
#: ``sim`` the lab rig, ``sim-small`` the same bench with a small camera, for fast tests,
#: ``sim-light`` the lab rig with a light 5 mm across (not a point).
SIMULATED_RIGS = ("sim", "sim-small", "sim-light")


def is_simulated(source: str | Path) -> bool:
    """Whether a rig choice names a shipped simulated rig (its simulators run in-process)."""
    return str(source) in SIMULATED_RIGS


def builtin_rig(name: str) -> Path:
    """Path of a rig shipped in ``resources/rigs`` (``"sim"`` -> ``sim.toml``)."""
    path = Path(str(resources.files("resources").joinpath("rigs", f"{name}.toml")))
    if not path.is_file():
        raise ConfigError(f"no built-in rig named {name!r}")
    return path


def load_rig(source: str | Path) -> RigConfig:
    """Read and validate a rig file; ``"sim"`` (or another bare name) is a shipped rig.

    Every role's driver is resolved and its settings checked by building the device once
    (drivers do no I/O before ``connect()``), so a bad key fails here, not mid-scan.
    """
    text = str(source)
    bare = "/" not in text and not text.endswith(".toml") and not Path(text).is_file()
    path = builtin_rig(text) if bare else Path(text)
    file = path.name
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ConfigError(f"{path}: rig file not found") from err
    except tomllib.TOMLDecodeError as err:
        raise FormatError(f"{file}: not valid TOML: {err}") from err
    except UnicodeDecodeError as err:
        raise FormatError(f"{file}: not UTF-8 text") from err
    return parse_rig(data, file=file)


def parse_rig(data: Mapping[str, Any], *, file: str = "rig.toml") -> RigConfig:
    """Validate a parsed rig file (see :func:`load_rig`)."""
    top = Section(data, file=file)
    rig = top.table("rig")
    name = rig.str("name", Path(file).stem)
    description = rig.str("description", "")
    rig.finish()
    roles: dict[str, RoleConfig] = {}
    for role in ROLES:
        if role not in top and role not in REQUIRED_ROLES:
            top.raw(role, None)
            continue
        sec = top.table(role, required=True)
        driver = sec.str("driver")
        settings = {k: v for k, v in sec.data.items() if k != "driver"}
        roles[role] = RoleConfig(role, driver, settings)
    geometry = _geometry(top.table("geometry", required=True), roles)
    top.finish()
    config = RigConfig(name, description, file, roles, geometry)
    for role in roles:
        device = config.build(role)
        if hasattr(device, "close"):
            device.close()
    return config


def _geometry(sec: Section, roles: Mapping[str, RoleConfig]) -> Geometry:
    axis = _unit_vector(sec, "light_arm_axis")
    zero = _unit_vector(sec, "light_arm_zero", (0.0, 0.0, -1.0))
    if abs(sum(a * z for a, z in zip(axis, zero, strict=True))) > 1e-6:
        raise sec.error(
            "light_arm_zero", f"expected a direction perpendicular to light_arm_axis, got {zero}"
        )
    cam = sec.table("camera", required=True)
    width = cam.int("width", min=1)
    height = cam.int("height", min=1)
    intrinsics = Intrinsics(
        fx=cam.float("fx", positive=True),
        fy=cam.float("fy", positive=True),
        cx=cam.float("cx", min=0.0, max=float(width)),
        cy=cam.float("cy", min=0.0, max=float(height)),
        width=width,
        height=height,
        distortion=cam.floats("distortion", (0.0,) * 5),
    )
    if len(intrinsics.distortion) not in (4, 5, 8, 12, 14):
        raise cam.error(
            "distortion",
            f"expected 4, 5, 8, 12 or 14 coefficients (OpenCV), got {len(intrinsics.distortion)}",
        )
    cam.finish()
    lim = sec.table("limits", required=True)
    limits: dict[str, SoftLimits] = {}
    for role in AXIS_ROLES:
        if role in roles:
            low, high = lim.floats(role, length=2)
            if low > high:
                raise lim.error(role, f"expected [low, high] with low <= high, got {[low, high]}")
            limits[role] = SoftLimits(low, high)
        elif role in lim:
            raise lim.error(role, f"limits for a role this rig does not have ([{role}] missing)")
    lim.finish()
    diameter = sec.float("sphere_diameter_mm", positive=True)
    for key in ("camera_distance_mm", "light_arm_radius_mm"):
        if sec.float(key, positive=True) <= diameter / 2:
            raise sec.error(key, f"expected more than the sphere's radius ({diameter / 2:g} mm)")
    stage_at: dict[str, float | None] = {}
    for key in ("stage_sample_mm", "stage_reference_mm"):
        if key in sec and "stage" not in roles:
            raise sec.error(key, "a stage position for a rig without a [stage]")
        value = sec.float(key, None) if key in sec else None
        if value is not None and value not in limits["stage"]:
            raise sec.error(key, f"{value:g} mm is outside the stage's soft limits")
        stage_at[key] = value
    light_diameter = sec.float("light_diameter_mm", 0.0, min=0.0)
    if light_diameter >= sec.float("light_arm_radius_mm", positive=True):
        raise sec.error("light_diameter_mm", "expected less than the light arm's radius")
    geometry = Geometry(
        sphere_diameter_mm=diameter,
        camera_distance_mm=sec.float("camera_distance_mm", positive=True),
        light_arm_radius_mm=sec.float("light_arm_radius_mm", positive=True),
        light_arm_axis=axis,
        exposure_ladder_s=sec.floats("exposure_ladder_s", positive=True, increasing=True),
        camera=intrinsics,
        limits=limits,
        light_arm_zero=zero,
        light_diameter_mm=light_diameter,
        reference_albedo=sec.float("reference_albedo", 0.99, min=0.0, max=1.0),
        **stage_at,
    )
    sec.finish()
    return geometry


def _unit_vector(sec: Section, key: str, default: Any = None) -> tuple[float, float, float]:
    """Three numbers read as a direction, normalised; the zero vector is an error."""
    vec = sec.floats(key, length=3) if default is None else sec.floats(key, default, length=3)
    norm = math.sqrt(sum(a * a for a in vec))
    if norm == 0:
        raise sec.error(key, "expected a non-zero vector, got [0, 0, 0]")
    return (vec[0] / norm, vec[1] / norm, vec[2] / norm)
