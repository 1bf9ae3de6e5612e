"""One photographed view, the step the scan and the calibration share.

move the arm and wait → read the actual angle → (meter, with ``exposures="auto"``) → capture
the bracket into a raw folder and fsync the camera's files → merge to HDR
(:func:`core.acquisition.hdr.hdr_from_raws`) → write the EXR with its metadata.

:func:`photograph` does all of it; the scan runs the steps one by one (:func:`move_arm`,
:func:`auto_bracket`, :func:`capture`, :func:`develop`) because it yields an event between
them. The devices are passed in (:mod:`core.acquisition.protocols`); nothing here talks to
hardware directly.

Exposures: a fixed bracket, or ``"auto"`` (:data:`AUTO`): a metering shot
(:func:`core.acquisition.hdr.meter`, ``{stem}_mK.dng`` next to the bracket) estimates the
sphere's radiance, a second one at the provisional longest exposure re-measures the dark end
(in the first it is mostly noise), and :func:`core.acquisition.hdr.choose_exposures` picks a
ladder whose shortest frame saturates no sphere pixel and whose longest lifts the dark pixels
the binning uses above the noise floor (:class:`AutoExposure`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.acquisition.bench import sphere_pixels
from core.acquisition.binning import SphereGeometry, map_pixels
from core.acquisition.hdr import (
    SATURATION,
    HdrImage,
    NoiseModel,
    bin_rgb,
    choose_exposures,
    hdr_from_raws,
    meter,
    read_raw,
    write_exr,
)
from core.acquisition.protocols import Camera, RawFrame, RotaryAxis, ScanDevices
from core.atomic import fsync_file
from core.errors import ConfigError
from core.grid import Grid

#: The ``exposures`` value that meters every view.
AUTO = "auto"


def check_exposures(exposures: Sequence[float] | str) -> bool:
    """Whether ``exposures`` asks for auto-bracketing (``"auto"``) rather than a fixed bracket.

    Raises
    ------
    ConfigError
        Another string, an empty bracket, or a time that is not a positive finite number of
        seconds.
    """
    if isinstance(exposures, str):
        if exposures != AUTO:
            raise ConfigError(f"exposures must be {AUTO!r} or a list of seconds, got {exposures!r}")
        return True
    try:
        times = [float(t) for t in exposures]
    except (TypeError, ValueError):
        raise ConfigError(f"a bracket needs exposure times in seconds, got {exposures!r}") from None
    if not times or not all(math.isfinite(t) and t > 0 for t in times):
        raise ConfigError(f"a bracket needs positive exposure times, got {times}")
    return False


# ---------------------------------------------------------------------------------------------
# Auto-bracketing


@dataclass(frozen=True)
class AutoExposure:
    """How ``exposures="auto"`` chooses a bracket (see
    :func:`core.acquisition.hdr.choose_exposures`).

    Attributes
    ----------
    highest : float
        The brightest sphere pixel's signal in the shortest frame (fraction of the range).
    dark_percentile : float
        Percentile of the binned pixels' radiance that counts as "the dark regions".
    dark_snr : float
        Signal-to-noise ratio those reach in the longest frame.
    ratio : float
        Factor between neighbouring exposures.
    max_frames : int
    start_s : float
        First metering exposure (later angles start from the previous shortest).
    longest_s : float or None
        Cap on any exposure, seconds; default the camera's longest.
    """

    highest: float = 0.8
    dark_percentile: float = 5.0
    dark_snr: float = 10.0
    ratio: float = 4.0
    max_frames: int = 8
    start_s: float = 0.01
    longest_s: float | None = None


@dataclass(frozen=True)
class Metered:
    """One auto-bracketing decision: the bracket and the metering shots behind it."""

    exposures_s: tuple[float, ...]
    shots: tuple[Path, ...]
    shot_exposures_s: tuple[float, ...]


def _camera_limits(camera: Camera, auto: AutoExposure) -> tuple[float, float]:
    lo, hi = 1e-5, 30.0
    meta = camera.metadata()
    rng = meta.get("exposure_range_s") if hasattr(meta, "get") else None
    if rng is not None and len(rng) == 2:
        lo, hi = float(rng[0]), float(rng[1])
    if auto.longest_s is not None:
        hi = min(hi, float(auto.longest_s))
    return lo, max(hi, lo)


def auto_bracket(
    camera: Camera,
    directory: Path,
    stem: str,
    *,
    sphere: np.ndarray,
    dark: np.ndarray,
    noise: NoiseModel,
    auto: AutoExposure | None = None,
    start_s: float | None = None,
) -> Metered:
    """Meter one view and choose its bracket.

    Parameters
    ----------
    camera : Camera
    directory : Path
        Where the metering shots go (``{stem}_m0.dng``, ...).
    stem : str
    sphere : ndarray of bool, shape (h, w)
        The sphere's pixels on the 2×2-binned HDR grid: none may saturate
        (:func:`sphere_mask`).
    dark : ndarray of bool, shape (h, w)
        The pixels whose dark end must clear the noise floor (those the binning uses,
        :func:`dark_mask`).
    noise : NoiseModel
    auto : AutoExposure
    start_s : float
        First metering exposure (default ``auto.start_s``).

    Returns
    -------
    Metered
    """
    auto = auto or AutoExposure()
    limits = _camera_limits(camera, auto)
    paths: list[Path] = []
    times: list[float] = []

    def capture(t: float) -> np.ndarray:
        frame = camera.capture_bracket([t], directory, f"{stem}_m{len(paths)}")[0]
        used = float(frame.exposure_s)
        raw = read_raw(frame.path, exposure_s=used)
        paths.append(Path(frame.path))
        times.append(used)
        # meter() divides by the time it asked for; the camera may have rounded it.
        return bin_rgb(raw.signal, raw.colours) * np.float32(t / used)

    region = np.repeat(np.asarray(sphere, bool)[..., None], 3, axis=2)
    estimate = meter(
        capture,
        start_s=auto.start_s if start_s is None else start_s,
        region=region,
        limits_s=limits,
    )
    dark_region = np.repeat(np.asarray(dark, bool)[..., None], 3, axis=2)

    def choose(x: np.ndarray) -> tuple[float, ...]:
        return choose_exposures(
            x,
            region=region,
            dark_region=dark_region,
            noise=noise,
            highest=auto.highest,
            dark_percentile=auto.dark_percentile,
            dark_snr=auto.dark_snr,
            ratio=auto.ratio,
            limits_s=limits,
            max_frames=auto.max_frames,
        )

    chosen = choose(estimate)
    if len(chosen) > 1:
        # A shot exposed for the highlight sees the dark end in its noise (which reads as
        # brighter than it is): measure the dark end again at the provisional longest
        # exposure, keeping the first estimate where that shot clips.
        t = chosen[-1]
        long_shot = capture(t).astype(np.float64)
        estimate = np.where(long_shot < SATURATION, long_shot / t, estimate)
        chosen = choose(estimate)
    return Metered(chosen, tuple(paths), tuple(times))


def _pixel_mask(geometry: SphereGeometry, flat: np.ndarray) -> np.ndarray:
    cam = geometry.bench.camera
    mask = np.zeros(cam.height * cam.width, dtype=bool)
    mask[flat] = True
    return mask.reshape(cam.height, cam.width)


def sphere_mask(geometry: SphereGeometry) -> np.ndarray:
    """The sphere's pixels on the geometry's grid, (h, w) bool: none may saturate."""
    cam = geometry.bench.camera
    hits = sphere_pixels(cam, geometry.bench.sphere)
    return _pixel_mask(geometry, hits.pixels[:, 1].astype(np.int64) * cam.width + hits.pixels[:, 0])


def dark_mask(geometry: SphereGeometry, light: np.ndarray) -> np.ndarray:
    """The pixels the binning uses with the light at ``light`` (every usable one if none)."""
    used = map_pixels(geometry, light, Grid(1, 1, 1)).pixel  # which pixels, not their bins
    mask = _pixel_mask(geometry, geometry.flat[used])
    return mask if mask.any() else _pixel_mask(geometry, geometry.flat)


# ---------------------------------------------------------------------------------------------
# The steps of one view


def move_arm(turntable: RotaryAxis, target_deg: float, *, timeout_s: float | None = None) -> float:
    """Move the arm to ``target_deg`` and wait; return the angle the axis reports."""
    turntable.move_to(target_deg, timeout=timeout_s)
    return float(turntable.position())


def capture(
    camera: Camera,
    exposures_s: Sequence[float],
    directory: Path,
    stem: str,
    *,
    also_sync: Sequence[Path] = (),
) -> list[RawFrame]:
    """Capture the bracket into ``directory`` as ``{stem}_{i}.<ext>`` and fsync the files.

    ``also_sync``: other files of the camera's that must be on disk too (metering shots).
    """
    frames = camera.capture_bracket(exposures_s, directory, stem)
    # A camera's own files: make sure they are on disk.
    for p in [*(Path(f.path) for f in frames), *also_sync]:
        fsync_file(p)
    return frames


def develop(
    frames: Sequence[RawFrame], exr_path: Path, *, noise: NoiseModel, meta: Mapping[str, Any]
) -> HdrImage:
    """Merge ``frames`` to HDR and write it to ``exr_path`` with the merge's metadata and
    ``meta``."""
    hdr = hdr_from_raws(
        [Path(f.path) for f in frames], exposures_s=[f.exposure_s for f in frames], noise=noise
    )
    write_exr(exr_path, hdr.radiance, meta={**hdr.meta, **meta})
    return hdr


@dataclass(frozen=True)
class Photo:
    """One photographed view.

    Attributes
    ----------
    actual_deg : float
        The arm angle the turntable reported.
    frames : list of RawFrame
        The bracket, on disk.
    hdr : HdrImage
        The merged image (written to the EXR).
    metered : Metered or None
        The auto-bracketing decision, when the bracket was metered.
    """

    actual_deg: float
    frames: list[RawFrame]
    hdr: HdrImage
    metered: Metered | None = None


def photograph(
    devices: ScanDevices,
    target_deg: float,
    *,
    exposures: Sequence[float] | Callable[[float], Metered],
    raw_dir: Path,
    stem: str,
    exr_path: Path,
    noise: NoiseModel,
    meta: Mapping[str, Any] | None = None,
    move_timeout_s: float | None = None,
) -> Photo:
    """Move the arm to ``target_deg``, capture a bracket, merge it and write the EXR.

    Parameters
    ----------
    devices : ScanDevices
        The turntable and the camera.
    target_deg : float
    exposures : sequence of float, or callable
        The bracket, seconds; or a function of the actual arm angle that meters the view and
        returns its bracket (:func:`auto_bracket`).
    raw_dir, stem : Path, str
        The raw files are ``raw_dir/{stem}_{i}.<ext>``.
    exr_path : Path
    noise : NoiseModel
    meta : mapping
        Written into the EXR after the merge's own and ``actual_deg``.
    move_timeout_s : float
    """
    actual = move_arm(devices.turntable, target_deg, timeout_s=move_timeout_s)
    if callable(exposures):
        metered: Metered | None = exposures(actual)
        bracket, shots = list(metered.exposures_s), metered.shots
    else:
        metered, bracket, shots = None, list(exposures), ()
    frames = capture(devices.camera, bracket, raw_dir, stem, also_sync=shots)
    hdr = develop(frames, exr_path, noise=noise, meta={**(meta or {}), "actual_deg": actual})
    return Photo(actual, frames, hdr, metered)
