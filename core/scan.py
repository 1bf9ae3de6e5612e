"""The scan procedure: a plain generator of events over objects that satisfy the device protocols.

Following bluesky's plans-as-generators, :func:`scan` does one step at a time and yields
what happened (:class:`Moved`, :class:`Captured`, :class:`Binned`, :class:`Progress`); the
caller drives it — the CLI with a progress bar, the GUI from a worker thread, a test with a
``for`` loop. Pausing is not iterating (``close()`` the generator, or drop it); resuming is a
fresh :func:`scan` on the same session, which reads the journal and skips the finished arm
angles. Nothing here talks to hardware directly: the turntable and the camera are passed in
(:mod:`devices.protocols` describes them), so core stays free of device I/O.

One arm angle: move and wait → read the actual angle → capture the bracket into ``raw/`` →
merge to HDR, write ``hdr/aNNNN.exr`` → bin with the light at the actual angle → write
``samples/aNNNN.npz`` → append the journal line (files first, line last).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from .atomic import fsync_file
from .binning import Accumulator, BinningOptions, SphereGeometry, brdf_samples
from .binning import reference_calibration as _reference_calibration
from .errors import ConfigError
from .hdr import NoiseModel, binned_camera, hdr_from_raws, write_exr
from .plans import Plan
from .radiometry import Calibration
from .rig import Bench
from .session import Session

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
        read it before resuming the iteration).
    """

    index: int
    angle_deg: float
    samples: int
    accumulator: Accumulator


@dataclass(frozen=True)
class Progress:
    """Arm angles done out of the total, with an estimate of the time left (seconds)."""

    done: int
    total: int
    elapsed_s: float
    eta_s: float | None


Event = Skipped | Moved | Captured | Binned | Progress


def _stem(index: int) -> str:
    return f"a{index:04d}"


def scan(
    devices: ScanDevices,
    bench: Bench,
    plan: Plan,
    session: Session,
    *,
    calibration: Calibration,
    exposures: Sequence[float],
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
        grid (:func:`core.hdr.binned_camera`).
    plan : Plan
        Restricted plans keep only their bins; a ``dense`` plan keeps every bin.
    session : Session
        Created with the same plan and angles (:meth:`Session.create`); its journal says
        which angles are done.
    calibration : Calibration, keyword-only
        Radiometric scale.
    exposures : sequence of float, keyword-only
        The bracket, seconds.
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
    keep = None if plan.method == "dense" else plan.bin_mask().ravel()
    exposures = [float(t) for t in exposures]
    done = session.finished()
    acc = Accumulator(grid)
    for entry in done.values():
        acc.add(session.read_samples(entry))
    total = len(todo)
    started = clock()
    measured_here = 0
    session.update(state="scanning")
    finished = False
    try:
        for index, target in enumerate(todo):
            if index in done:
                yield Skipped(index, target)
                continue
            devices.turntable.move_to(target, timeout=move_timeout_s)
            actual = float(devices.turntable.position())
            yield Moved(index, target, actual)
            raw_dir = session.folder_of("raw")
            frames = devices.camera.capture_bracket(exposures, raw_dir, _stem(index))
            paths = [Path(f.path) for f in frames]
            for p in paths:  # a camera's own files: make sure they are on disk
                fsync_file(p)
            yield Captured(index, tuple(paths), tuple(float(f.exposure_s) for f in frames))
            hdr = hdr_from_raws(paths, exposures_s=[f.exposure_s for f in frames], noise=noise)
            hdr_rel = f"hdr/{_stem(index)}.exr"
            session.folder_of("hdr")
            write_exr(
                session.folder / hdr_rel,
                hdr.radiance,
                meta={**hdr.meta, "index": index, "target_deg": target, "actual_deg": actual},
            )
            light = bench.arm.light_position(actual)
            samples = brdf_samples(hdr.radiance, geometry, light, grid, calibration, keep_bins=keep)
            samples_rel = session.write_samples(index, samples, angle_deg=actual)
            raw_rel = [p.relative_to(session.folder).as_posix() for p in paths]
            if not keep_raw:
                for p in paths:
                    p.unlink(missing_ok=True)
                raw_rel = []
            session.append_journal(
                {
                    "index": index,
                    "target_deg": target,
                    "actual_deg": actual,
                    "exposures_s": [float(f.exposure_s) for f in frames],
                    "raw": raw_rel,
                    "hdr": hdr_rel,
                    "samples": samples_rel,
                    "n_samples": len(samples.bins),
                    "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                }
            )
            done[index] = {}
            acc.add(samples)
            measured_here += 1
            yield Binned(index, actual, len(samples.bins), acc)
            elapsed = clock() - started
            left = total - len(done)
            eta = elapsed / measured_here * left if measured_here else None
            yield Progress(len(done), total, elapsed, eta)
        session.rebuild_bins()
        finished = True
    finally:
        # Runs on close() (a pause) too; a kill -9 leaves "scanning", which resume accepts.
        session.update(state="finished" if finished else "paused")


def measure_reference(
    devices: ScanDevices,
    bench: Bench,
    session: Session,
    *,
    albedo: float,
    angle_deg: float,
    exposures: Sequence[float],
    reference_mm: float | None = None,
    sample_mm: float | None = None,
    noise: NoiseModel | None = None,
    options: BinningOptions | None = None,
    move_timeout_s: float | None = None,
) -> Calibration:
    """Photograph the white reference and store the radiometric scale in the session.

    With a stage, it moves to ``reference_mm`` first and back to ``sample_mm`` after. The
    bracket lands in ``raw/reference_*`` and ``hdr/reference.exr``.
    """
    if reference_mm is not None:
        if devices.stage is None:
            raise ConfigError("the white reference needs the stage, and this rig has none")
        devices.stage.move_to(reference_mm, timeout=move_timeout_s)
    try:
        devices.turntable.move_to(angle_deg, timeout=move_timeout_s)
        actual = float(devices.turntable.position())
        frames = devices.camera.capture_bracket(
            [float(t) for t in exposures], session.folder_of("raw"), "reference"
        )
    finally:
        if reference_mm is not None and sample_mm is not None and devices.stage is not None:
            devices.stage.move_to(sample_mm, timeout=move_timeout_s)
    noise = noise or NoiseModel.from_metadata(devices.camera.metadata())
    hdr = hdr_from_raws(
        [f.path for f in frames], exposures_s=[f.exposure_s for f in frames], noise=noise
    )
    write_exr(
        session.folder_of("hdr") / "reference.exr",
        hdr.radiance,
        meta={**hdr.meta, "actual_deg": actual, "albedo": albedo},
    )
    geometry = SphereGeometry(
        Bench(binned_camera(bench.camera), bench.sphere, bench.arm),
        options=options or session.options,
    )
    cal = _reference_calibration(
        hdr.radiance, geometry, bench.arm.light_position(actual), albedo=albedo
    )
    cal = Calibration(cal.scale, cal.reference_albedo, {**cal.residuals, "arm_angle_deg": actual})
    session.set_calibration(cal)
    return cal
