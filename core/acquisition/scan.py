"""The scan procedure: a plain generator of events over objects that satisfy the device protocols.

Following bluesky's plans-as-generators, :func:`scan` does one step at a time and yields
what happened (:class:`Moved`, :class:`Captured`, :class:`Binned`, :class:`Progress`); the
caller drives it — the CLI with a progress bar, the GUI from a worker thread, a test with a
``for`` loop. Pausing is not iterating (``close()`` the generator, or drop it); resuming is a
fresh :func:`scan` on the same session, which reads the journal and skips the finished arm
angles. Nothing here talks to hardware directly: the turntable and the camera are passed in
(:mod:`devices.protocols` describes them), so core stays free of device I/O.

One arm angle: move and wait → read the actual angle → capture the bracket into ``raw/`` →
merge to HDR, write ``hdr/aNNNN.exr`` → bin every usable pixel with the light at the actual
angle (every bin the photo sees, whatever the plan) → write ``samples/aNNNN.npz`` → append
the journal line (files first, line last).

Processing beside the next move: the merge, the EXR, the binning and the samples file of a photo
run on one worker thread while the arm moves to the next arm angle; the generator waits for them,
appends the photo's journal line (still in order, still after its files) and yields its
``Binned`` and ``Progress``, then ``Moved`` for the angle the arm has reached meanwhile. The
events keep their order. A move that fails meanwhile (an alarm, Ctrl-C) still lets the photo
finish and be journaled before the error goes up; a kill leaves at worst a photo's files without
its journal line, which a resume redoes.

Exposures: a fixed bracket (the default, e.g. the rig's ladder), or ``exposures="auto"``: at every
arm angle a metering shot (:func:`core.acquisition.hdr.meter`, ``raw/aNNNN_mK.dng``) estimates the
sphere's radiance, a second one at the provisional longest exposure re-measures the dark end (in the
first it is mostly noise), and :func:`core.acquisition.hdr.choose_exposures` picks a ladder whose
shortest frame saturates no sphere pixel and whose longest lifts the dark pixels the binning uses
above the noise floor (:class:`AutoExposure`). The journal line records the exposures used and the
metering shots; ``session.json`` keeps ``exposure_mode`` and the ladder's bounds
(``exposure_bounds_s``, the shortest and longest exposure used so far). Metering at every angle
costs two frames per angle (one more when the previous angle's exposure clips); the highlight and
the terminator move with the arm, so one metering for the whole scan would clip or starve some
angles.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from core.acquisition.bench import Bench, sphere_pixels
from core.acquisition.binning import (
    Accumulator,
    BinningOptions,
    Samples,
    SphereGeometry,
    brdf_samples,
    map_pixels,
)
from core.acquisition.binning import reference_calibration as _reference_calibration
from core.acquisition.hdr import (
    SATURATION,
    NoiseModel,
    bin_rgb,
    binned_camera,
    choose_exposures,
    hdr_from_raws,
    meter,
    read_raw,
    write_exr,
)
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.session import Session
from core.atomic import fsync_file
from core.errors import ConfigError
from core.grid import Grid
from core.plans import Plan
from core.progress import Progress

# ---------------------------------------------------------------------------------------------
# What the scan needs from the devices (structural, like devices.protocols, without importing it)


class _Axis(Protocol):
    def move_to(self, target: float, *, timeout: float | None = None) -> Any: ...
    def position(self) -> float: ...


class _Camera(Protocol):
    def capture_bracket(self, exposures_s: Sequence[float], directory: Path, stem: str) -> list: ...
    def metadata(self) -> Any: ...


@dataclass
class ScanDevices:
    """The rig's devices, connected.

    Attributes
    ----------
    turntable : RotaryAxis
        The light arm (degrees).
    camera : Camera
    stage : LinearAxis or None
        The sample changer; needed only to photograph the white reference.
    """

    turntable: _Axis
    camera: _Camera
    stage: _Axis | None = None


# ---------------------------------------------------------------------------------------------
# Events


@dataclass(frozen=True)
class Skipped:
    """An arm angle the journal already has (resume)."""

    index: int
    angle_deg: float


@dataclass(frozen=True)
class Moved:
    """The arm reached an angle: ``actual_deg`` is what the axis reports."""

    index: int
    target_deg: float
    actual_deg: float


@dataclass(frozen=True)
class Captured:
    """The bracket of one arm angle is on disk."""

    index: int
    frames: tuple[Path, ...]
    exposures_s: tuple[float, ...]


@dataclass(frozen=True)
class Binned:
    """One arm angle is binned and journaled.

    Attributes
    ----------
    index, angle_deg
    samples : int
        Samples this angle added.
    accumulator : Accumulator
        Running count/sum/sum² over all finished angles (for the live preview; shared,
        read it before resuming the iteration). It holds every bin the photos saw.
    plan_measured, plan_bins : int
        The plan's coverage so far: its bins with a sample, of all its bins.
    """

    index: int
    angle_deg: float
    samples: int
    accumulator: Accumulator
    plan_measured: int = 0
    plan_bins: int = 0


Event = Skipped | Moved | Captured | Binned | Progress


def _stem(index: int) -> str:
    return f"a{index:04d}"


#: The ``exposures`` value that meters every arm angle.
AUTO = "auto"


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


def _camera_limits(camera: _Camera, auto: AutoExposure) -> tuple[float, float]:
    lo, hi = 1e-5, 30.0
    meta = camera.metadata()
    rng = meta.get("exposure_range_s") if hasattr(meta, "get") else None
    if rng is not None and len(rng) == 2:
        lo, hi = float(rng[0]), float(rng[1])
    if auto.longest_s is not None:
        hi = min(hi, float(auto.longest_s))
    return lo, max(hi, lo)


def auto_bracket(
    camera: _Camera,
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
        The sphere's pixels on the 2×2-binned HDR grid: none may saturate.
    dark : ndarray of bool, shape (h, w)
        The pixels whose dark end must clear the noise floor (those the binning uses).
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


def _sphere_mask(geometry: SphereGeometry) -> np.ndarray:
    cam = geometry.bench.camera
    hits = sphere_pixels(cam, geometry.bench.sphere)
    return _pixel_mask(geometry, hits.pixels[:, 1].astype(np.int64) * cam.width + hits.pixels[:, 0])


def _dark_mask(geometry: SphereGeometry, light: np.ndarray, grid: Grid) -> np.ndarray:
    used = map_pixels(geometry, light, grid).pixel
    mask = _pixel_mask(geometry, geometry.flat[used])
    return mask if mask.any() else _pixel_mask(geometry, geometry.flat)


def scan(
    devices: ScanDevices,
    bench: Bench,
    plan: Plan,
    session: Session,
    *,
    calibration: RadiometricScale,
    exposures: Sequence[float] | str,
    auto: AutoExposure | None = None,
    angles: Sequence[float] | None = None,
    noise: NoiseModel | None = None,
    options: BinningOptions | None = None,
    move_timeout_s: float | None = None,
    keep_raw: bool = True,
    clock: Callable[[], float] = time.monotonic,
) -> Iterator[Event]:
    """Measure ``plan`` into ``session``, one arm angle at a time, yielding events.

    Parameters
    ----------
    devices : ScanDevices
        Connected turntable and camera.
    bench : Bench
        Full-resolution geometry of the raw frames (calibrated); binning uses its 2×2-binned
        grid (:func:`core.acquisition.hdr.binned_camera`).
    plan : Plan
        What the scan is for (its coverage is reported, :class:`Binned`); every photo keeps
        the samples of every bin it sees, whatever the plan.
    session : Session
        Created with the same plan and angles (:meth:`Session.create`); its journal says
        which angles are done.
    calibration : RadiometricScale, keyword-only
        Radiometric scale.
    exposures : sequence of float or "auto", keyword-only
        The bracket, seconds; or ``"auto"`` to meter every arm angle (module notes).
    auto : AutoExposure, keyword-only
        Settings of ``"auto"`` (default :class:`AutoExposure`).
    angles : sequence of float, keyword-only
        Arm angles in order; default the session's. Must equal the session's when given.
    noise : NoiseModel, keyword-only
        Default: from the camera's metadata.
    options : BinningOptions, keyword-only
        Default: the session's.
    move_timeout_s : float, keyword-only
    keep_raw : bool, keyword-only
        False deletes each raw bracket once its EXR is on disk.
    clock : callable, keyword-only
        Monotonic seconds, for the ETA.

    Yields
    ------
    Skipped, Moved, Captured, Binned, Progress
    """
    if plan.grid != session.grid:
        raise ConfigError(
            f"plan {plan.name} is on a {plan.grid} grid, the session on {session.grid}"
        )
    todo = [float(a) for a in (session.angles_deg if angles is None else angles)]
    if angles is not None and session.angles_deg and todo != session.angles_deg:
        raise ConfigError("these arm angles differ from the session's; resume with the session's")
    grid = plan.grid
    geometry = SphereGeometry(
        Bench(binned_camera(bench.camera), bench.sphere, bench.arm),
        options=options or session.options,
    )
    noise = noise or NoiseModel.from_metadata(devices.camera.metadata())
    plan_mask = plan.bin_mask().ravel()
    plan_bins = int(np.count_nonzero(plan_mask))
    metering = check_exposures(exposures)
    fixed = [] if metering else [float(t) for t in exposures]
    sphere = _sphere_mask(geometry) if metering else None
    bounds = session.info.get("exposure_bounds_s") if metering else None
    next_start: float | None = None
    done = session.finished()
    acc = Accumulator(grid)
    for entry in done.values():
        acc.add(session.read_samples(entry))
    total = len(todo)
    started = clock()
    measured_here = 0
    session.update(state="scanning", **({"exposure_mode": AUTO} if metering else {}))
    finished = False
    pending = [i for i, _ in enumerate(todo) if i not in done]
    moved_to: tuple[int, float] | None = None  # the next angle, reached while processing
    # One worker processes a photo (decode, merge, EXR, binning, samples) while the arm moves
    # to the next angle; the journal is written here, in order, after the files are on disk.
    worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="scan-processing")
    try:
        for index, target in enumerate(todo):
            if index in done:
                yield Skipped(index, target)
                continue
            if moved_to is not None and moved_to[0] == index:
                actual = moved_to[1]
            else:
                devices.turntable.move_to(target, timeout=move_timeout_s)
                actual = float(devices.turntable.position())
            moved_to = None
            yield Moved(index, target, actual)
            raw_dir = session.folder_of("raw")
            light = bench.arm.light_position(actual)
            metered: Metered | None = None
            bracket = fixed
            if metering:
                assert sphere is not None
                metered = auto_bracket(
                    devices.camera,
                    raw_dir,
                    _stem(index),
                    sphere=sphere,
                    dark=_dark_mask(geometry, light, grid),
                    noise=noise,
                    auto=auto,
                    start_s=next_start,
                )
                bracket = list(metered.exposures_s)
                next_start = bracket[0]
            frames = devices.camera.capture_bracket(bracket, raw_dir, _stem(index))
            paths = [Path(f.path) for f in frames]
            # A camera's own files (the metering shots too): make sure they are on disk.
            for p in [*paths, *([] if metered is None else metered.shots)]:
                fsync_file(p)
            yield Captured(index, tuple(paths), tuple(float(f.exposure_s) for f in frames))
            job = _Photo(index, target, actual, light, tuple(frames), metered)
            future = worker.submit(
                _process, job, session, geometry, grid, calibration, noise, keep_raw
            )
            later = [i for i in pending if i > index]
            try:
                if later:  # move on meanwhile
                    nxt = later[0]
                    devices.turntable.move_to(todo[nxt], timeout=move_timeout_s)
                    moved_to = (nxt, float(devices.turntable.position()))
            finally:
                # Whatever the move did, this photo is processed and journaled first.
                entry, samples = future.result()
                if metered is not None:
                    wider = _widen(bounds, entry["exposures_s"])
                    if wider != bounds:  # the session keeps the ladder's bounds so far
                        bounds = wider
                        session.update(exposure_bounds_s=bounds)
                session.append_journal(entry)
                done[index] = {}
                acc.add(samples)
                measured_here += 1
            covered = acc.measured_bins(plan_mask)
            yield Binned(index, actual, len(samples.bins), acc, covered, plan_bins)
            elapsed = clock() - started
            left = total - len(done)
            eta = elapsed / measured_here * left if measured_here else None
            yield Progress(len(done), total, elapsed_s=elapsed, eta_s=eta)
        session.rebuild_bins()
        finished = True
    finally:
        worker.shutdown(wait=True)  # a photo in progress finishes its files (not journaled)
        # Runs on close() (a pause) too; a kill -9 leaves "scanning", which resume accepts.
        session.update(state="finished" if finished else "paused")


@dataclass(frozen=True)
class _Photo:
    """One captured arm angle, handed to the processing worker."""

    index: int
    target_deg: float
    actual_deg: float
    light: np.ndarray
    frames: tuple[Any, ...]
    metered: Metered | None


def _process(
    job: _Photo,
    session: Session,
    geometry: SphereGeometry,
    grid: Grid,
    calibration: RadiometricScale,
    noise: NoiseModel,
    keep_raw: bool,
) -> tuple[dict[str, Any], Samples]:
    """Merge, write the EXR, bin every pixel, write the samples: the journal entry and samples.

    Runs on the scan's worker thread; writes only this photo's own files (atomically), never
    the journal or ``session.json``.
    """
    index, frames, metered = job.index, job.frames, job.metered
    paths = [Path(f.path) for f in frames]
    hdr = hdr_from_raws(paths, exposures_s=[f.exposure_s for f in frames], noise=noise)
    hdr_rel = f"hdr/{_stem(index)}.exr"
    session.folder_of("hdr")
    write_exr(
        session.folder / hdr_rel,
        hdr.radiance,
        meta={
            **hdr.meta,
            "index": index,
            "target_deg": job.target_deg,
            "actual_deg": job.actual_deg,
        },
    )
    samples = brdf_samples(hdr.radiance, geometry, job.light, grid, calibration)
    samples_rel = session.write_samples(index, samples, angle_deg=job.actual_deg)
    raw_rel = [p.relative_to(session.folder).as_posix() for p in paths]
    shots = [] if metered is None else list(metered.shots)
    shots_rel = [p.relative_to(session.folder).as_posix() for p in shots]
    if not keep_raw:
        for p in [*paths, *shots]:
            p.unlink(missing_ok=True)
        raw_rel, shots_rel = [], []
    entry: dict[str, Any] = {
        "index": index,
        "target_deg": job.target_deg,
        "actual_deg": job.actual_deg,
        "exposures_s": [float(f.exposure_s) for f in frames],
        "raw": raw_rel,
        "hdr": hdr_rel,
        "samples": samples_rel,
        "n_samples": len(samples.bins),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if metered is not None:
        entry["exposure_mode"] = AUTO
        entry["metering"] = {"exposures_s": list(metered.shot_exposures_s), "raw": shots_rel}
    return entry, samples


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


def _widen(bounds: Any, used: Sequence[float]) -> list[float]:
    lo, hi = min(used), max(used)
    if bounds:
        lo, hi = min(lo, float(bounds[0])), max(hi, float(bounds[1]))
    return [lo, hi]


def measure_reference(
    devices: ScanDevices,
    bench: Bench,
    session: Session,
    *,
    albedo: float,
    angle_deg: float,
    exposures: Sequence[float] | str,
    auto: AutoExposure | None = None,
    reference_mm: float | None = None,
    sample_mm: float | None = None,
    noise: NoiseModel | None = None,
    options: BinningOptions | None = None,
    move_timeout_s: float | None = None,
) -> RadiometricScale:
    """Photograph the white reference and store the radiometric scale in the session.

    With a stage, it moves to ``reference_mm`` first and back to ``sample_mm`` after. The
    bracket lands in ``raw/reference_*`` and ``hdr/reference.exr``. ``exposures="auto"``
    meters the white sphere first (:func:`auto_bracket`, ``raw/reference_mK.dng``).
    """
    metering = check_exposures(exposures)
    noise = noise or NoiseModel.from_metadata(devices.camera.metadata())
    geometry = SphereGeometry(
        Bench(binned_camera(bench.camera), bench.sphere, bench.arm),
        options=options or session.options,
    )
    if reference_mm is not None:
        if devices.stage is None:
            raise ConfigError("the white reference needs the stage, and this rig has none")
        devices.stage.move_to(reference_mm, timeout=move_timeout_s)
    try:
        devices.turntable.move_to(angle_deg, timeout=move_timeout_s)
        actual = float(devices.turntable.position())
        bracket = [] if metering else [float(t) for t in exposures]
        if metering:
            bracket = list(
                auto_bracket(
                    devices.camera,
                    session.folder_of("raw"),
                    "reference",
                    sphere=_sphere_mask(geometry),
                    dark=_dark_mask(geometry, bench.arm.light_position(actual), session.grid),
                    noise=noise,
                    auto=auto,
                ).exposures_s
            )
        frames = devices.camera.capture_bracket(bracket, session.folder_of("raw"), "reference")
    finally:
        if reference_mm is not None and sample_mm is not None and devices.stage is not None:
            devices.stage.move_to(sample_mm, timeout=move_timeout_s)
    hdr = hdr_from_raws(
        [f.path for f in frames], exposures_s=[f.exposure_s for f in frames], noise=noise
    )
    write_exr(
        session.folder_of("hdr") / "reference.exr",
        hdr.radiance,
        meta={**hdr.meta, "actual_deg": actual, "albedo": albedo},
    )
    cal = _reference_calibration(
        hdr.radiance, geometry, bench.arm.light_position(actual), albedo=albedo
    )
    cal = RadiometricScale(
        cal.scale, cal.reference_albedo, {**cal.residuals, "arm_angle_deg": actual}
    )
    session.set_calibration(cal)
    return cal
