"""A rig's calibration as a file: :class:`RigCalibration`, its JSON layout, reading and writing.

The fits (:mod:`core.acquisition.calibration.fits`) and the procedure
(:mod:`core.acquisition.calibration.procedure`) produce one; ``session.json`` stores it
(:mod:`core.acquisition.session`), ``brdflab calibrate --out`` writes it
(:func:`write_calibration`), and a later session of the same rig reuses it
(:func:`read_calibration`, :func:`check_rig`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.acquisition.bench import Bench, PinholeCamera, Sphere
from core.acquisition.calibration.fits import adjusted_arm
from core.acquisition.radiometry import RadiometricScale
from core.atomic import atomic_write
from core.errors import ConfigError, FormatError
from core.jsonfile import read_json_object

#: Version of :meth:`RigCalibration.to_dict`'s layout.
SCHEMA_VERSION = 1


def _floats(values: object, n: int | None, what: str) -> tuple[float, ...]:
    arr = np.asarray(values, dtype=np.float64).ravel()
    if (n is not None and arr.size != n) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be {n or 'some'} finite numbers, got {values!r}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class RigCalibration:
    """A rig's calibration: intrinsics, sphere, arm zero and tilt, radiometric scale.

    Attributes
    ----------
    intrinsics : (fx, fy, cx, cy)
        Pixels, on the grid the calibration was made on.
    distortion : tuple of float
        OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]).
    sphere_centre_mm : (x, y, z)
        Sphere centre in the world (camera) frame.
    sphere_radius_mm : float
    arm_zero_offset_deg : float
    arm_tilt_deg : (tx, tz)
        See :func:`adjusted_arm`.
    radiometry : RadiometricScale or None
        Per-channel scale from the white reference.
    residuals : dict
        ``outline_px``, ``arm_deg``, ``charuco_rms_px``, ... (JSON-able numbers).
    rig : str or None
        Name of the rig it was measured on (a calibration is reusable on that rig only).
    """

    intrinsics: tuple[float, float, float, float]
    distortion: tuple[float, ...] = ()
    sphere_centre_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sphere_radius_mm: float = 1.0
    arm_zero_offset_deg: float = 0.0
    arm_tilt_deg: tuple[float, float] = (0.0, 0.0)
    radiometry: RadiometricScale | None = None
    residuals: Mapping[str, Any] = field(default_factory=dict)
    rig: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "intrinsics", _floats(self.intrinsics, 4, "intrinsics"))
        object.__setattr__(self, "distortion", _floats(self.distortion, None, "distortion"))
        object.__setattr__(
            self, "sphere_centre_mm", _floats(self.sphere_centre_mm, 3, "sphere centre")
        )
        object.__setattr__(self, "arm_tilt_deg", _floats(self.arm_tilt_deg, 2, "arm tilt"))
        if not (np.isfinite(self.sphere_radius_mm) and self.sphere_radius_mm > 0):
            raise ValueError(f"sphere radius must be positive, got {self.sphere_radius_mm}")
        if not np.isfinite(self.arm_zero_offset_deg):
            raise ValueError("arm zero offset must be finite")
        fx, fy = self.intrinsics[:2]
        if not (fx > 0 and fy > 0):
            raise ValueError("focal lengths must be positive")

    def bench(self, nominal: Bench) -> Bench:
        """The calibrated bench: ``nominal``'s image size and pose, calibrated parts.

        The arm keeps its radius and nominal directions, turned by the fitted zero and tilt,
        and pivots about the calibrated sphere centre.
        """
        cam = nominal.camera
        fx, fy, cx, cy = self.intrinsics
        camera = PinholeCamera(fx, fy, cx, cy, cam.width, cam.height, cam.rotation, cam.translation)
        sphere = Sphere(np.asarray(self.sphere_centre_mm), self.sphere_radius_mm)
        arm = adjusted_arm(nominal.arm, self.arm_zero_offset_deg, self.arm_tilt_deg)
        return Bench(camera, sphere, arm.about(sphere.centre))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data (for ``session.json`` or a rig's calibration file)."""
        return {
            "schema": SCHEMA_VERSION,
            "rig": self.rig,
            "intrinsics": list(self.intrinsics),
            "distortion": list(self.distortion),
            "sphere": {
                "centre_mm": list(self.sphere_centre_mm),
                "radius_mm": self.sphere_radius_mm,
            },
            "arm": {
                "zero_offset_deg": self.arm_zero_offset_deg,
                "tilt_deg": list(self.arm_tilt_deg),
            },
            "radiometry": None if self.radiometry is None else self.radiometry.to_dict(),
            "residuals": {k: _jsonable(v) for k, v in self.residuals.items()},
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "calibration") -> RigCalibration:
        """Inverse of :meth:`to_dict`; a FormatError names what is wrong."""
        if not isinstance(data, Mapping):
            raise FormatError(f"{where}: not a rig calibration (a JSON object expected)")
        try:
            version = data.get("schema")
            if version != SCHEMA_VERSION:
                raise FormatError(
                    f"{where}: unknown calibration schema {version!r} (expected {SCHEMA_VERSION})"
                )
            rad = data.get("radiometry")
            return cls(
                intrinsics=data["intrinsics"],
                distortion=data.get("distortion", ()),
                sphere_centre_mm=data["sphere"]["centre_mm"],
                sphere_radius_mm=float(data["sphere"]["radius_mm"]),
                arm_zero_offset_deg=float(data["arm"]["zero_offset_deg"]),
                arm_tilt_deg=data["arm"].get("tilt_deg", (0.0, 0.0)),
                radiometry=None
                if rad is None
                else RadiometricScale.from_dict(rad, where=f"{where}: radiometry"),
                residuals=dict(data.get("residuals", {})),
                rig=None if data.get("rig") is None else str(data["rig"]),
            )
        except FormatError:
            raise  # already names the file and the problem
        except KeyError as err:
            raise FormatError(f"{where}: bad rig calibration (missing key {err})") from None
        except (TypeError, ValueError, AttributeError) as err:
            raise FormatError(f"{where}: bad rig calibration ({err})") from None


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def write_calibration(path: str | os.PathLike, cal: RigCalibration) -> Path:
    """Write ``cal`` as JSON (:meth:`RigCalibration.to_dict`), atomically; returns the path."""
    text = json.dumps(cal.to_dict(), indent=2, allow_nan=False) + "\n"
    return atomic_write(Path(path), text.encode("utf-8"))


def read_calibration(source: str | os.PathLike | RigCalibration) -> RigCalibration:
    """A rig calibration from a ``calibration.json`` file or a session folder.

    Parameters
    ----------
    source : path-like or RigCalibration
        A file written by :func:`write_calibration` (``brdflab calibrate --out``), or a
        session folder whose ``session.json`` holds a rig calibration.

    Raises
    ------
    FormatError
        Missing file, not JSON, not a calibration, unknown schema, or a session without a
        rig calibration; the message names the file.
    """
    if isinstance(source, RigCalibration):
        return source
    path = Path(source)
    if path.is_dir():
        from core.acquisition.session import (
            Session,  # the session module needs this one's sibling only
        )

        session = Session.open(path)
        cal = session.rig_calibration
        if cal is None:
            raise FormatError(
                f"{path}: this session has no rig calibration (it was measured without one)"
            )
        return cal
    if not path.is_file():
        raise FormatError(f"{path}: no such calibration file or session folder")
    data = read_json_object(path, what="a rig calibration")
    if data.get("kind") == "brdflab-session":
        raise FormatError(f"{path}: a session file; give its folder instead")
    return RigCalibration.from_dict(data, where=str(path))


def check_rig(cal: RigCalibration, rig_name: str, *, where: str = "calibration") -> None:
    """Refuse a calibration measured on another rig (a calibration without a name passes).

    Raises
    ------
    ConfigError
    """
    if cal.rig is not None and cal.rig != rig_name:
        raise ConfigError(
            f"{where}: this calibration is of rig {cal.rig!r}, not {rig_name!r}; "
            f"calibrate rig {rig_name!r} (brdflab calibrate) or use one of its sessions"
        )
