"""The scan procedure: a plain generator of events over objects that satisfy the device protocols.

Following bluesky's plans-as-generators, :func:`scan` does one step at a time and yields
what happened (:class:`Moved`, :class:`Captured`, :class:`Binned`, :class:`Progress`); the
caller drives it — the CLI with a progress bar, the GUI from a worker thread, a test with a
``for`` loop. Pausing is not iterating (``close()`` the generator, or drop it); resuming is a
fresh :func:`scan` on the same session, which reads the journal and skips the finished arm
angles. Nothing here talks to hardware directly: the turntable and the camera are passed in
(:mod:`core.acquisition.protocols` describes them), so core stays free of device I/O.

One arm angle (the view's steps are :mod:`core.acquisition.photo`'s): move and wait → read the
actual angle → capture the bracket into ``raw/`` → merge to HDR, write ``hdr/aNNNN.exr`` → bin
every usable pixel with the light at the actual angle (every bin the photo sees, whatever the
plan) → write ``samples/aNNNN.npz`` → append the journal line (files first, line last).

Processing beside the next move: the merge, the EXR, the binning and the samples file of a photo
run on one worker thread while the arm moves to the next arm angle; the generator waits for them,
appends the photo's journal line (still in order, still after its files) and yields its
``Binned`` and ``Progress``, then ``Moved`` for the angle the arm has reached meanwhile. The
events keep their order. A move that fails meanwhile (an alarm, Ctrl-C) still lets the photo
finish and be journaled before the error goes up; a kill leaves at worst a photo's files without
its journal line, which a resume redoes.

Exposures: a fixed bracket (the default, e.g. the rig's ladder), or ``exposures="auto"``, which
meters every arm angle (:func:`core.acquisition.photo.auto_bracket`, ``raw/aNNNN_mK.dng``). The
journal line records the exposures used and the metering shots; ``session.json`` keeps
``exposure_mode`` and the ladder's bounds (``exposure_bounds_s``, the shortest and longest
exposure used so far). Metering costs two frames per angle (one more when the previous angle's
exposure clips); the highlight and the terminator move with the arm, so one metering for the
whole scan would clip or starve some angles.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.acquisition.bench import Bench
from core.acquisition.binning import (
    Accumulator,
    BinningOptions,
    Samples,
    SphereGeometry,
    brdf_samples,
)
from core.acquisition.hdr import NoiseModel, binned_camera
from core.acquisition.photo import (
    AUTO,
    AutoExposure,
    Metered,
    auto_bracket,
    capture,
    check_exposures,
    dark_mask,
    develop,
    move_arm,
    sphere_mask,
)
from core.acquisition.protocols import RawFrame, ScanDevices
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.session import Session
from core.errors import ConfigError
from core.plans import Plan
from core.progress import Progress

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


def _stem(index: int) -> str:
    return f"a{index:04d}"


# ---------------------------------------------------------------------------------------------
# The scan


@dataclass
class _Run:
    """What the steps of one scan share: its settings, and what it has done so far."""

    devices: ScanDevices
    bench: Bench  # full resolution (the light's position)
    session: Session
    geometry: SphereGeometry  # the 2×2-binned grid the HDR images are on
    calibration: RadiometricScale
    noise: NoiseModel
    plan_mask: np.ndarray  # the plan's bins, bool (grid.size,): its coverage is reported
    fixed: list[float]  # the bracket, unless metering
    auto: AutoExposure | None
    sphere: np.ndarray | None  # the sphere's pixels, when metering
    move_timeout_s: float | None
    keep_raw: bool
    clock: Callable[[], float]
    done: dict[int, Any]  # journal entries by index
    acc: Accumulator
    total: int
    started: float
    bounds: Any = None  # session.json's exposure_bounds_s, when metering
    next_start: float | None = None  # the next metering's first exposure
    measured_here: int = 0

    @property
    def metering(self) -> bool:
        return self.sphere is not None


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
    todo = _arm_angles(plan, session, angles)
    run = _start(
        devices,
        bench,
        plan,
        session,
        calibration=calibration,
        exposures=exposures,
        auto=auto,
        noise=noise,
        options=options,
        move_timeout_s=move_timeout_s,
        keep_raw=keep_raw,
        clock=clock,
        total=len(todo),
    )
    session.update(state="scanning", **({"exposure_mode": AUTO} if run.metering else {}))
    finished = False
    # One worker processes a photo while the arm moves to the next angle (module notes).
    worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="scan-processing")
    pending = [i for i in range(len(todo)) if i not in run.done]
    reached: tuple[int, float] | None = None  # the next angle, reached while processing
    try:
        for index, target in enumerate(todo):
            if index in run.done:
                yield Skipped(index, target)
                continue
            if reached is not None and reached[0] == index:
                actual = reached[1]
            else:
                actual = move_arm(run.devices.turntable, target, timeout_s=run.move_timeout_s)
            yield Moved(index, target, actual)
            photo = yield from _capture_angle(run, index, target, actual)
            future = worker.submit(_process, photo, run)
            later = [i for i in pending if i > index]
            try:
                reached = None
                if later:  # move on meanwhile
                    nxt = later[0]
                    turntable = run.devices.turntable
                    reached = (nxt, move_arm(turntable, todo[nxt], timeout_s=run.move_timeout_s))
            finally:
                # Whatever the move did, this photo is processed and journaled first.
                samples = _journal(run, photo, *future.result())
            yield from _binned(run, index, actual, samples)
        session.rebuild_bins()
        finished = True
    finally:
        worker.shutdown(wait=True)  # a photo in progress finishes its files (not journaled)
        # Runs on close() (a pause) too; a kill -9 leaves "scanning", which resume accepts.
        session.update(state="finished" if finished else "paused")


def _arm_angles(plan: Plan, session: Session, angles: Sequence[float] | None) -> list[float]:
    """The arm angles to go through, checked against the session's plan and angles."""
    if plan.grid != session.grid:
        raise ConfigError(
            f"plan {plan.name} is on a {plan.grid} grid, the session on {session.grid}"
        )
    todo = [float(a) for a in (session.angles_deg if angles is None else angles)]
    if angles is not None and session.angles_deg and todo != session.angles_deg:
        raise ConfigError("these arm angles differ from the session's; resume with the session's")
    return todo


def _start(
    devices: ScanDevices,
    bench: Bench,
    plan: Plan,
    session: Session,
    *,
    calibration: RadiometricScale,
    exposures: Sequence[float] | str,
    auto: AutoExposure | None,
    noise: NoiseModel | None,
    options: BinningOptions | None,
    move_timeout_s: float | None,
    keep_raw: bool,
    clock: Callable[[], float],
    total: int,
) -> _Run:
    """The scan's state before its first arm angle: the geometry, the bracket, and the
    accumulators filled with the angles the journal already has."""
    geometry = SphereGeometry(
        Bench(binned_camera(bench.camera), bench.sphere, bench.arm),
        options=options or session.options,
    )
    noise = noise or NoiseModel.from_metadata(devices.camera.metadata())
    metering = check_exposures(exposures)
    done = session.finished()
    acc = Accumulator(plan.grid)
    for entry in done.values():
        acc.add(session.read_samples(entry))
    return _Run(
        devices=devices,
        bench=bench,
        session=session,
        geometry=geometry,
        calibration=calibration,
        noise=noise,
        plan_mask=plan.bin_mask().ravel(),
        fixed=[] if metering else [float(t) for t in exposures],
        auto=auto,
        sphere=sphere_mask(geometry) if metering else None,
        move_timeout_s=move_timeout_s,
        keep_raw=keep_raw,
        clock=clock,
        done=done,
        acc=acc,
        total=total,
        started=clock(),
        bounds=session.info.get("exposure_bounds_s") if metering else None,
    )


@dataclass(frozen=True)
class _Photo:
    """One captured arm angle, handed to the processing worker."""

    index: int
    target_deg: float
    actual_deg: float
    light: np.ndarray
    frames: tuple[RawFrame, ...]
    metered: Metered | None


def _capture_angle(run: _Run, index: int, target: float, actual: float) -> Iterator[Event]:
    """(Meter and) capture the bracket at the arm angle reached; yields :class:`Captured` and
    returns the :class:`_Photo` to process."""
    raw_dir = run.session.folder_of("raw")
    light = run.bench.arm.light_position(actual)
    metered = _meter(run, raw_dir, index, light) if run.metering else None
    bracket = run.fixed if metered is None else list(metered.exposures_s)
    shots = () if metered is None else metered.shots
    frames = capture(run.devices.camera, bracket, raw_dir, _stem(index), also_sync=shots)
    yield Captured(
        index, tuple(Path(f.path) for f in frames), tuple(float(f.exposure_s) for f in frames)
    )
    return _Photo(index, target, actual, light, tuple(frames), metered)


def _process(photo: _Photo, run: _Run) -> tuple[str, Samples, str]:
    """Merge, write the EXR, bin every pixel, write the samples (the worker thread): the EXR's
    and the samples' paths in the session, and the samples.

    Writes only this photo's own files (atomically), never the journal or ``session.json``.
    """
    session, index = run.session, photo.index
    hdr_rel = f"hdr/{_stem(index)}.exr"
    session.folder_of("hdr")
    hdr = develop(
        photo.frames,
        session.folder / hdr_rel,
        noise=run.noise,
        meta={"index": index, "target_deg": photo.target_deg, "actual_deg": photo.actual_deg},
    )
    samples = brdf_samples(hdr.radiance, run.geometry, photo.light, session.grid, run.calibration)
    samples_rel = session.write_samples(index, samples, angle_deg=photo.actual_deg)
    return hdr_rel, samples, samples_rel


def _journal(run: _Run, photo: _Photo, hdr_rel: str, samples: Samples, samples_rel: str) -> Samples:
    """Append a processed photo's journal line (its files are on disk); its samples."""
    entry = _journal_entry(
        run,
        photo.index,
        photo.target_deg,
        photo.actual_deg,
        photo.frames,
        photo.metered,
        hdr_rel=hdr_rel,
        samples_rel=samples_rel,
        n_samples=len(samples.bins),
    )
    if photo.metered is not None:
        _widen_bounds(run, photo.frames)
    run.session.append_journal(entry)
    return samples


def _meter(run: _Run, raw_dir: Path, index: int, light: np.ndarray) -> Metered:
    """Auto-bracket one arm angle, starting from the previous angle's shortest exposure."""
    assert run.sphere is not None
    metered = auto_bracket(
        run.devices.camera,
        raw_dir,
        _stem(index),
        sphere=run.sphere,
        dark=dark_mask(run.geometry, light),
        noise=run.noise,
        auto=run.auto,
        start_s=run.next_start,
    )
    run.next_start = metered.exposures_s[0]
    return metered


def _journal_entry(
    run: _Run,
    index: int,
    target: float,
    actual: float,
    frames: Sequence[RawFrame],
    metered: Metered | None,
    *,
    hdr_rel: str,
    samples_rel: str,
    n_samples: int,
) -> dict[str, Any]:
    """The journal line of one arm angle; without ``keep_raw`` its raw files are deleted first."""
    paths = [Path(f.path) for f in frames]
    shots = [] if metered is None else list(metered.shots)
    raw_rel = [p.relative_to(run.session.folder).as_posix() for p in paths]
    shots_rel = [p.relative_to(run.session.folder).as_posix() for p in shots]
    if not run.keep_raw:
        for p in [*paths, *shots]:
            p.unlink(missing_ok=True)
        raw_rel, shots_rel = [], []
    entry: dict[str, Any] = {
        "index": index,
        "target_deg": target,
        "actual_deg": actual,
        "exposures_s": [float(f.exposure_s) for f in frames],
        "raw": raw_rel,
        "hdr": hdr_rel,
        "samples": samples_rel,
        "n_samples": n_samples,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if metered is not None:
        entry["exposure_mode"] = AUTO
        entry["metering"] = {"exposures_s": list(metered.shot_exposures_s), "raw": shots_rel}
    return entry


def _widen_bounds(run: _Run, frames: Sequence[RawFrame]) -> None:
    """Keep the auto-bracketed ladder's bounds so far in ``session.json``."""
    wider = _widen(run.bounds, [float(f.exposure_s) for f in frames])
    if wider != run.bounds:
        run.bounds = wider
        run.session.update(exposure_bounds_s=wider)


def _widen(bounds: Any, used: Sequence[float]) -> list[float]:
    lo, hi = min(used), max(used)
    if bounds:
        lo, hi = min(lo, float(bounds[0])), max(hi, float(bounds[1]))
    return [lo, hi]


def _binned(run: _Run, index: int, actual: float, samples: Samples) -> Iterator[Event]:
    """Count a journaled arm angle in: yields :class:`Binned` and the :class:`Progress`."""
    run.done[index] = {}
    run.acc.add(samples)
    run.measured_here += 1
    covered = run.acc.measured_bins(run.plan_mask)
    plan_bins = int(np.count_nonzero(run.plan_mask))
    yield Binned(index, actual, len(samples.bins), run.acc, covered, plan_bins)
    elapsed = run.clock() - run.started
    left = run.total - len(run.done)
    eta = elapsed / run.measured_here * left if run.measured_here else None
    yield Progress(len(run.done), run.total, elapsed_s=elapsed, eta_s=eta)
