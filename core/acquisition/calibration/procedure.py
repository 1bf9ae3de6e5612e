"""The rig calibration procedure: a plain generator over objects that satisfy the device protocols.

Like :func:`core.acquisition.scan.scan`, :func:`calibrate` does one step at a time and yields what
happened; the caller drives it (``brdflab calibrate``, the GUI's Calibrate page from a
worker, a test with a ``for`` loop). Closing the generator stops it between views.

Steps (each view is a bracket merged to HDR, :func:`core.acquisition.photo.photograph`, on the
2×2-binned grid):

1. **Sphere.** The sample sphere lit from ``±sphere_angle_deg``: the outline of the two views'
   pixelwise maximum, a fully lit disk
   (:func:`core.acquisition.calibration.fits.fit_sphere_outline`), gives the direction to the
   centre, and the apparent radius with the known diameter gives the distance
   (:func:`core.acquisition.calibration.fits.sphere_from_outline`).
2. **Highlights.** The specular highlight at several arm angles
   (:func:`core.acquisition.calibration.fits.find_highlight`) fixes the arm's zero offset and the
   tilt of its axis (:func:`core.acquisition.calibration.fits.fit_arm_zero`), the arm pivoting about
   the fitted centre. A glossy sample gives the sharpest highlight; a diffuse one has none, and the
   fit then reports a large residual (see :func:`residual_lines`).
3. **Reference** (when a stage and its reference position exist): the white reference of
   known albedo, binned with the calibrated geometry, gives the per-channel radiometric
   scale (:func:`white_reference`, :func:`core.acquisition.binning.reference_calibration`).

Intrinsics are the nominal bench's (or a given calibration's, e.g. from ChArUco views with
:func:`core.acquisition.calibration.fits.intrinsics_from_charuco`): at the rig's long focal length
the sphere and highlights cannot separate them from the pose.

Raw brackets go to ``directory/raw/``, merged HDR images to ``directory/hdr/`` (stems
``cal_sphere_a``, ``cal_sphere_b``, ``cal_highlight_NN`` and ``reference``), so that a
session folder can be the directory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Generator, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.acquisition.bench import Bench, LightArm, PinholeCamera, Sphere
from core.acquisition.binning import BinningOptions, SphereGeometry, reference_calibration
from core.acquisition.calibration.files import RigCalibration
from core.acquisition.calibration.fits import (
    OutlineFit,
    find_highlight,
    fit_arm_zero,
    fit_sphere_outline,
    intrinsics_from_charuco,
    sphere_from_outline,
)
from core.acquisition.hdr import HdrImage, NoiseModel, binned_camera, hdr_from_raws
from core.acquisition.photo import (
    AutoExposure,
    Metered,
    Photo,
    auto_bracket,
    check_exposures,
    dark_mask,
    photograph,
    sphere_mask,
)
from core.acquisition.protocols import DeviceError, ScanDevices
from core.acquisition.radiometry import RadiometricScale
from core.errors import BrdflabError, ConfigError
from core.progress import Progress

#: Arm angles (degrees) of the highlight views: both sides of the camera, unevenly spaced
#: so that the zero offset and both tilts are conditioned.
DEFAULT_ARM_ANGLES: tuple[float, ...] = (-70.0, -40.0, -15.0, 20.0, 45.0, 75.0)

#: Residuals above these get a warning in :func:`residual_lines`.
OUTLINE_WARN_PX = 0.5
ARM_WARN_DEG = 0.5
RADIOMETRY_WARN = 0.05

STEPS = ("sphere", "highlight", "reference")


class CalibrationError(BrdflabError):
    """A calibration step could not measure what it needs (no sphere in view, no highlight)."""


# ---------------------------------------------------------------------------------------------
# Events


@dataclass(frozen=True)
class CalibrationImage:
    """One photographed view.

    Attributes
    ----------
    step : str
        ``"sphere"``, ``"highlight"`` or ``"reference"``.
    angle_deg : float
        The arm angle the turntable reported for the view.
    image : ndarray, shape (H, W, 3), float32
        Merged HDR radiance on the 2×2-binned grid (signal per second; NaN: saturated).
    outline : OutlineFit or None
        The fitted outline (binned pixels) when ``step == "sphere"``.
    highlight_px : (u, v) or None
        The highlight centroid (binned pixels, green channel) when ``step == "highlight"``.
    """

    step: str
    angle_deg: float
    image: np.ndarray
    outline: OutlineFit | None = None
    highlight_px: tuple[float, float] | None = None


@dataclass(frozen=True)
class Calibrated:
    """The last event: the finished calibration (with its residuals)."""

    calibration: RigCalibration


CalibrationEvent = CalibrationImage | Progress | Calibrated


# ---------------------------------------------------------------------------------------------
# The procedure


def calibrate(
    devices: ScanDevices,
    nominal: Bench,
    *,
    directory: Path,
    exposures_s: Sequence[float],
    arm_angles_deg: Sequence[float] = DEFAULT_ARM_ANGLES,
    sphere_angle_deg: float = 20.0,
    albedo: float | None = None,
    reference_mm: float | None = None,
    sample_mm: float | None = None,
    intrinsics: RigCalibration | None = None,
    options: BinningOptions | None = None,
    noise: NoiseModel | None = None,
    move_timeout_s: float | None = None,
) -> Iterator[CalibrationEvent]:
    """Calibrate the bench's sphere, arm and radiometric scale, yielding events.

    Parameters
    ----------
    devices : ScanDevices
        Connected turntable and camera; the stage only for the white reference.
    nominal : Bench
        The rig file's full-resolution bench (image size, sphere diameter, arm radius and
        nominal directions).
    directory : Path, keyword-only
        Where the raw brackets (``raw/``) and HDR images (``hdr/``) go; created if missing.
    exposures_s : sequence of float, keyword-only
        The bracket, seconds.
    arm_angles_deg : sequence of float, keyword-only
        Arm angles of the highlight views (at least 2; 3+ to fit the tilt).
    sphere_angle_deg : float, keyword-only
        The outline views are at ``±sphere_angle_deg``, the white reference at
        ``+sphere_angle_deg`` (the sphere nearly fully lit, the light clear of the lens).
    albedo : float, keyword-only
        The white reference's albedo; needed with ``reference_mm``.
    reference_mm, sample_mm : float, keyword-only
        Stage positions of the white reference and the sample. Without ``reference_mm``
        there is no radiometric step and the scale stays 1 (``residuals["uncalibrated"]``).
    intrinsics : RigCalibration, keyword-only
        Take the intrinsics (and distortion, ``charuco_rms_px``) from this calibration
        instead of the nominal bench.
    options : BinningOptions, keyword-only
        For the white reference's pixels.
    noise : NoiseModel, keyword-only
        Default: from the camera's metadata.
    move_timeout_s : float, keyword-only

    Yields
    ------
    CalibrationImage, Progress, and last :class:`Calibrated`.

    Raises
    ------
    CalibrationError
        No sphere outline or no highlight could be measured.
    ConfigError
        Bad arguments (too few arm angles, a reference without a stage or an albedo).
    """
    angles, exposures = _checked(devices, arm_angles_deg, exposures_s, albedo, reference_mm)
    views = _Views.open(
        devices,
        Path(directory),
        exposures=exposures,
        noise=noise,
        move_timeout_s=move_timeout_s,
        total=2 + len(angles) + int(reference_mm is not None),
    )
    # Full-resolution camera with the chosen intrinsics; the fits work on its binned grid.
    full, distortion = _camera(nominal, intrinsics)
    binned = binned_camera(full)
    if devices.stage is not None and sample_mm is not None:
        devices.stage.move_to(sample_mm, timeout=move_timeout_s)
    outline, sphere = yield from _sphere_step(views, binned, nominal, sphere_angle_deg)
    highlights, actuals = yield from _highlight_step(views, angles, outline)
    geometry_only = _fit_geometry(
        full, distortion, binned, nominal.arm, outline, sphere, highlights, actuals, intrinsics
    )
    radiometry, noted = yield from _radiometry_step(
        views,
        geometry_only.bench(nominal),
        albedo=albedo,
        angle_deg=sphere_angle_deg,
        reference_mm=reference_mm,
        sample_mm=sample_mm,
        options=options,
    )
    residuals = {**geometry_only.residuals, **noted}
    yield views.progress("calibrated")
    yield Calibrated(
        dataclasses.replace(
            geometry_only,
            radiometry=radiometry,
            residuals=residuals,
            rig=intrinsics.rig if intrinsics is not None else None,
        )
    )


def _checked(
    devices: ScanDevices,
    arm_angles_deg: Sequence[float],
    exposures_s: Sequence[float],
    albedo: float | None,
    reference_mm: float | None,
) -> tuple[list[float], list[float]]:
    """The arm angles and the bracket as floats; a ConfigError for bad arguments."""
    angles = [float(a) for a in arm_angles_deg]
    if len(angles) < 2:
        raise ConfigError("calibration needs at least two arm angles for the highlights")
    exposures = [float(t) for t in exposures_s]
    if not exposures:
        raise ConfigError("calibration needs at least one exposure")
    with_reference = reference_mm is not None
    if with_reference and devices.stage is None:
        raise ConfigError("the white reference needs the stage, and this rig has none")
    if with_reference and not (albedo is not None and 0 < albedo <= 1):
        raise ConfigError(f"the white reference needs an albedo in (0, 1], got {albedo!r}")
    return angles, exposures


@dataclass
class _Views:
    """How the calibration photographs its views, and how many it has taken."""

    devices: ScanDevices
    directory: Path  # raw/ and hdr/ inside
    exposures: list[float]
    noise: NoiseModel
    move_timeout_s: float | None
    total: int  # views in all
    done: int = 0

    @classmethod
    def open(
        cls,
        devices: ScanDevices,
        directory: Path,
        *,
        exposures: list[float],
        noise: NoiseModel | None,
        move_timeout_s: float | None,
        total: int,
    ) -> _Views:
        """Create ``directory/raw`` and ``directory/hdr``; the noise defaults to the camera's."""
        (directory / "raw").mkdir(parents=True, exist_ok=True)
        (directory / "hdr").mkdir(parents=True, exist_ok=True)
        noise = noise or NoiseModel.from_metadata(devices.camera.metadata())
        return cls(devices, directory, exposures, noise, move_timeout_s, total)

    def progress(self, message: str) -> Progress:
        return Progress(self.done, self.total, message)

    def shoot(self, stem: str, angle: float) -> Photo:
        """One view at arm ``angle``: ``raw/{stem}_*`` and ``hdr/{stem}.exr``."""
        return photograph(
            self.devices,
            angle,
            exposures=self.exposures,
            raw_dir=self.directory / "raw",
            stem=stem,
            exr_path=self.directory / "hdr" / f"{stem}.exr",
            noise=self.noise,
            meta={"calibration_step": stem},
            move_timeout_s=self.move_timeout_s,
        )


def _camera(
    nominal: Bench, intrinsics: RigCalibration | None
) -> tuple[PinholeCamera, tuple[float, ...]]:
    """The full-resolution camera with the given intrinsics (else the nominal's), and its
    distortion."""
    cam = nominal.camera
    if intrinsics is not None:
        fx, fy, cx, cy = intrinsics.intrinsics
        distortion = intrinsics.distortion
    else:
        fx, fy, cx, cy = cam.fx, cam.fy, cam.cx, cam.cy
        distortion = ()
    full = PinholeCamera(fx, fy, cx, cy, cam.width, cam.height, cam.rotation, cam.translation)
    return full, distortion


def _sphere_step(
    views: _Views, binned: PinholeCamera, nominal: Bench, sphere_angle_deg: float
) -> Generator[CalibrationEvent, None, tuple[OutlineFit, Sphere]]:
    """Step 1: the sphere's outline from two views lit from either side; returns
    ``(outline, sphere)``.

    Their pixelwise maximum is the whole disk, with no terminator to bias the fit
    (docs/calibration.md has what a part-lit disk did).
    """
    photos = []
    for stem, target in (("cal_sphere_a", sphere_angle_deg), ("cal_sphere_b", -sphere_angle_deg)):
        yield views.progress(f"photographing the sphere at {target:g}°")
        photos.append(views.shoot(stem, target))
        views.done += 1
    lit = np.fmax(photos[0].hdr.radiance, photos[1].hdr.radiance)  # NaN (saturated) only if both
    try:
        outline = fit_sphere_outline(lit, binned)
        sphere = sphere_from_outline(
            binned, outline.centre_px, outline.radius_px, nominal.sphere.radius
        )
    except ValueError as err:
        raise CalibrationError(f"sphere outline: {err}") from None
    for photo in photos:
        yield CalibrationImage("sphere", photo.actual_deg, photo.hdr.radiance, outline=outline)
    return outline, sphere


def _highlight_step(
    views: _Views, angles: Sequence[float], outline: OutlineFit
) -> Generator[CalibrationEvent, None, tuple[list[np.ndarray], list[float]]]:
    """Step 2: the highlight at each arm angle; returns ``(highlights_px, actual angles)``."""
    highlights: list[np.ndarray] = []
    actuals: list[float] = []
    for i, target in enumerate(angles):
        yield views.progress(f"photographing the highlight at {target:g}°")
        photo = views.shoot(f"cal_highlight_{i:02d}", target)
        actual = photo.actual_deg
        try:
            # Green only: a binned pixel's red and blue sit ¼ px off its centre in opposite
            # directions, so a coloured highlight's summed centroid is pulled towards one of
            # them (docs/calibration.md).
            uv = find_highlight(photo.hdr.radiance[..., 1], outline)
        except ValueError as err:
            raise CalibrationError(f"highlight at arm {actual:g}°: {err}") from None
        highlights.append(uv)
        actuals.append(actual)
        views.done += 1
        yield CalibrationImage(
            "highlight", actual, photo.hdr.radiance, highlight_px=(float(uv[0]), float(uv[1]))
        )
    return highlights, actuals


def _fit_geometry(
    full: PinholeCamera,
    distortion: tuple[float, ...],
    binned: PinholeCamera,
    nominal_arm: LightArm,
    outline: OutlineFit,
    sphere: Sphere,
    highlights: list[np.ndarray],
    actuals: list[float],
    intrinsics: RigCalibration | None,
) -> RigCalibration:
    """The arm's zero and tilt from the highlights (the arm pivoting about the fitted centre),
    and the geometry with its residuals (and the ChArUco ones of given intrinsics)."""
    arm = nominal_arm.about(sphere.centre)
    try:
        arm_fit = fit_arm_zero(np.array(highlights), actuals, binned, sphere, arm)
    except ValueError as err:
        raise CalibrationError(f"arm zero: {err}") from None
    residuals: dict[str, object] = {
        "outline_px": outline.residual_px,
        "sphere_distance_mm": float(np.linalg.norm(sphere.centre - full.centre)),
        "arm_deg": arm_fit.residual_deg,
        "arm_tilt_fitted": arm_fit.tilt_deg != (0.0, 0.0),
        "arm_angles_deg": actuals,
        "highlights_px": [[float(u), float(v)] for u, v in highlights],
    }
    if intrinsics is not None:
        for key in ("charuco_rms_px", "charuco_views"):
            if key in intrinsics.residuals:
                residuals[key] = intrinsics.residuals[key]
    return RigCalibration(
        intrinsics=(full.fx, full.fy, full.cx, full.cy),
        distortion=distortion,
        sphere_centre_mm=sphere.centre,
        sphere_radius_mm=sphere.radius,
        arm_zero_offset_deg=arm_fit.zero_offset_deg,
        arm_tilt_deg=arm_fit.tilt_deg,
        residuals=residuals,
    )


def _radiometry_step(
    views: _Views,
    bench: Bench,
    *,
    albedo: float | None,
    angle_deg: float,
    reference_mm: float | None,
    sample_mm: float | None,
    options: BinningOptions | None,
) -> Generator[CalibrationEvent, None, tuple[RadiometricScale, dict[str, object]]]:
    """Step 3: the white reference, binned with the calibrated ``bench``; returns the scale
    and the residuals it adds. Without ``reference_mm``: a scale of 1, marked uncalibrated."""
    if reference_mm is None:
        # Without a white reference in view the values stay relative, and the file says so.
        return RadiometricScale(np.ones(3), residuals={"uncalibrated": True}), {
            "uncalibrated": True
        }
    assert albedo is not None
    yield views.progress("photographing the white reference")
    reference = white_reference(
        views.devices,
        bench,
        directory=views.directory,
        albedo=albedo,
        angle_deg=angle_deg,
        exposures=views.exposures,
        reference_mm=reference_mm,
        sample_mm=sample_mm,
        noise=views.noise,
        options=options,
        move_timeout_s=views.move_timeout_s,
    )
    views.done += 1
    yield CalibrationImage("reference", reference.actual_deg, reference.hdr.radiance)
    mad = list(reference.scale.residuals["relative_mad"])
    return reference.scale, {"radiometry_relative_mad": mad}


@dataclass(frozen=True)
class WhiteReference:
    """The white reference's view and the radiometric scale it gives.

    Attributes
    ----------
    actual_deg : float
        The arm angle the turntable reported.
    hdr : HdrImage
        The merged view (``hdr/reference.exr``).
    scale : RadiometricScale
        Its residuals include ``arm_angle_deg``.
    """

    actual_deg: float
    hdr: HdrImage
    scale: RadiometricScale


def white_reference(
    devices: ScanDevices,
    bench: Bench,
    *,
    directory: Path,
    albedo: float,
    angle_deg: float,
    exposures: Sequence[float] | str,
    reference_mm: float | None = None,
    sample_mm: float | None = None,
    auto: AutoExposure | None = None,
    noise: NoiseModel | None = None,
    options: BinningOptions | None = None,
    move_timeout_s: float | None = None,
) -> WhiteReference:
    """Step 3: photograph the white reference and measure the radiometric scale.

    The reference must sit where the sample sits; it is binned with ``bench`` (the calibrated
    one, :func:`core.acquisition.binning.reference_calibration`).

    Parameters
    ----------
    devices : ScanDevices
    bench : Bench
        Full resolution, calibrated.
    directory : Path, keyword-only
        The bracket lands in ``raw/reference_*``, the merged view in ``hdr/reference.exr``.
    albedo : float, keyword-only
    angle_deg : float, keyword-only
        The arm angle of the view.
    exposures : sequence of float or "auto", keyword-only
        The bracket, or ``"auto"`` to meter the white sphere first
        (:func:`core.acquisition.photo.auto_bracket`, ``raw/reference_mK.dng``).
    reference_mm, sample_mm : float, keyword-only
        With ``reference_mm`` the stage moves there first, and back to ``sample_mm`` after.
    auto : AutoExposure, keyword-only
    noise : NoiseModel, keyword-only
        Default: from the camera's metadata.
    options : BinningOptions, keyword-only
        For the reference's pixels.
    move_timeout_s : float, keyword-only

    Raises
    ------
    CalibrationError
        No usable pixel of the reference.
    ConfigError
        Bad exposures, or ``reference_mm`` without a stage.
    """
    metering = check_exposures(exposures)
    noise = noise or NoiseModel.from_metadata(devices.camera.metadata())
    geometry = SphereGeometry(
        Bench(binned_camera(bench.camera), bench.sphere, bench.arm), options=options
    )
    directory = Path(directory)
    raw_dir, hdr_dir = directory / "raw", directory / "hdr"
    raw_dir.mkdir(parents=True, exist_ok=True)
    hdr_dir.mkdir(parents=True, exist_ok=True)

    def metered(actual: float) -> Metered:
        return auto_bracket(
            devices.camera,
            raw_dir,
            "reference",
            sphere=sphere_mask(geometry),
            dark=dark_mask(geometry, bench.arm.light_position(actual)),
            noise=noise,
            auto=auto,
        )

    with _reference_in_view(devices, reference_mm, sample_mm, move_timeout_s):
        photo = photograph(
            devices,
            angle_deg,
            exposures=metered if metering else [float(t) for t in exposures],
            raw_dir=raw_dir,
            stem="reference",
            exr_path=hdr_dir / "reference.exr",
            noise=noise,
            meta={"calibration_step": "reference"},
            move_timeout_s=move_timeout_s,
        )
    light = bench.arm.light_position(photo.actual_deg)
    try:
        scale = reference_calibration(photo.hdr.radiance, geometry, light, albedo=albedo)
    except BrdflabError as err:
        raise CalibrationError(str(err)) from None
    scale = RadiometricScale(
        scale.scale, scale.reference_albedo, {**scale.residuals, "arm_angle_deg": photo.actual_deg}
    )
    return WhiteReference(photo.actual_deg, photo.hdr, scale)


def run_calibration(events: Iterator[CalibrationEvent]) -> RigCalibration:
    """Drive :func:`calibrate` to the end and return its calibration."""
    result = None
    for ev in events:
        if isinstance(ev, Calibrated):
            result = ev.calibration
    if result is None:
        raise CalibrationError("the calibration ended without a result")
    return result


# ---------------------------------------------------------------------------------------------
# Intrinsics from ChArUco views


def charuco_intrinsics(
    raw_paths: Sequence[str | os.PathLike],
    board: Any,
    nominal: PinholeCamera,
    *,
    rig: str | None = None,
) -> RigCalibration:
    """Camera intrinsics from raw views of a ChArUco board, as a calibration to pass on.

    Each raw file is decoded and binned 2×2 like every calibration view
    (:mod:`core.acquisition.hdr`); the corners are fitted on the binned grid with the nominal camera
    as the guess (:func:`core.acquisition.calibration.fits.intrinsics_from_charuco`) and the result
    is moved back to the raw pixel grid (``f = 2 f'``, ``c = 2 c' + 0.5``; distortion is in
    normalised coordinates and does not change).

    Parameters
    ----------
    raw_paths : sequence of path-like
        One raw file (DNG, ...) per board view; at least 3 in which the board is found.
    board : cv2.aruco.CharucoBoard
    nominal : PinholeCamera
        The rig file's camera (raw grid): the guess, and the image size.
    rig : str, keyword-only
        The rig's name, recorded in the result.

    Returns
    -------
    RigCalibration
        Only ``intrinsics``, ``distortion`` and the residuals ``charuco_rms_px`` (raw px)
        and ``charuco_views`` are meaningful: give it as ``intrinsics=`` to
        :func:`calibrate` (``brdflab calibrate --charuco DIR``).

    Raises
    ------
    CalibrationError
        Fewer than 3 views show the board.
    """
    images = [hdr_from_raws([p]).radiance.sum(axis=-1) for p in raw_paths]
    try:
        fit = intrinsics_from_charuco(images, board, guess=binned_camera(nominal))
    except ValueError as err:
        raise CalibrationError(f"ChArUco intrinsics: {err} ({len(images)} raw files)") from None
    return RigCalibration(
        intrinsics=(2 * fit.fx, 2 * fit.fy, 2 * fit.cx + 0.5, 2 * fit.cy + 0.5),
        distortion=tuple(fit.dist),
        rig=rig,
        residuals={"charuco_rms_px": 2 * fit.rms_px, "charuco_views": len(images)},
    )


# ---------------------------------------------------------------------------------------------
# Reporting


def residual_lines(cal: RigCalibration) -> list[str]:
    """Human-readable lines: the fitted values and their residuals, with warnings.

    Parameters
    ----------
    cal : RigCalibration

    Returns
    -------
    list of str
        One line per quantity (no trailing newlines).
    """
    r = cal.residuals
    lines = []
    if cal.rig:
        lines.append(f"rig {cal.rig}")
    fx, fy, cx, cy = cal.intrinsics
    charuco = r.get("charuco_rms_px")
    lines.append(
        f"intrinsics fx {fx:.1f} fy {fy:.1f} cx {cx:.2f} cy {cy:.2f} px"
        + (f" (ChArUco reprojection {float(charuco):.3f} px)" if charuco is not None else "")
    )
    x, y, z = cal.sphere_centre_mm
    line = f"sphere centre ({x:.3f}, {y:.3f}, {z:.2f}) mm, radius {cal.sphere_radius_mm:.3f} mm"
    if "outline_px" in r:
        out = float(r["outline_px"])
        line += f"; outline residual {out:.3f} px"
        if out > OUTLINE_WARN_PX:
            line += f" (WARNING: above {OUTLINE_WARN_PX} px)"
    lines.append(line)
    tx, tz = cal.arm_tilt_deg
    line = f"arm zero offset {cal.arm_zero_offset_deg:+.3f}°, tilt ({tx:+.3f}°, {tz:+.3f}°)"
    if "arm_deg" in r:
        arm = float(r["arm_deg"])
        n = len(r.get("arm_angles_deg", []))
        line += f"; residual {arm:.3f}° over {n} highlights"
        if not r.get("arm_tilt_fitted", True):
            line += " (tilt not fitted)"
        if arm > ARM_WARN_DEG:
            line += f" (WARNING: above {ARM_WARN_DEG}°; is the sample glossy?)"
    lines.append(line)
    rad = cal.radiometry
    if rad is None or rad.residuals.get("uncalibrated") or r.get("uncalibrated"):
        lines.append("radiometric scale: uncalibrated (no white reference in view), relative")
    else:
        mad = rad.residuals.get("relative_mad")
        line = "radiometric scale " + ", ".join(f"{k:.4g}" for k in rad.scale)
        line += f" (albedo {rad.reference_albedo:g})"
        if mad is not None:
            worst = max(float(v) for v in mad)
            line += "; spread " + ", ".join(f"{100 * float(v):.2f} %" for v in mad)
            if worst > RADIOMETRY_WARN:
                line += f" (WARNING: above {100 * RADIOMETRY_WARN:.0f} %)"
        lines.append(line)
    return lines


@contextlib.contextmanager
def _reference_in_view(
    devices: ScanDevices,
    reference_mm: float | None,
    sample_mm: float | None,
    move_timeout_s: float | None,
) -> Iterator[None]:
    """With ``reference_mm``: the stage there, and back to ``sample_mm`` (if given) after.

    Back after success, and after an error of the procedure (a fit), so that no later scan
    photographs the reference; not after a device error, Ctrl-C or an abort (the generator
    closed): then the caller stops the axes, and moving the stage would hold that up.
    """
    if reference_mm is None:
        yield
        return
    if devices.stage is None:
        raise ConfigError("the white reference needs the stage, and this rig has none")
    devices.stage.move_to(reference_mm, timeout=move_timeout_s)
    try:
        yield
    except (DeviceError, KeyboardInterrupt, GeneratorExit):
        raise
    except BaseException:
        if sample_mm is not None:
            devices.stage.move_to(sample_mm, timeout=move_timeout_s)
        raise
    if sample_mm is not None:
        devices.stage.move_to(sample_mm, timeout=move_timeout_s)
