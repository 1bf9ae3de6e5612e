"""Set up a scan of a session on a rig: one runner for the command line and the GUI.

:func:`open_scan` does everything between "here is a rig, a plan and a folder" and the
:func:`core.acquisition.scan.scan` generator: it checks the request against the folder (a new
session, or one to resume with the same plan), connects the rig (for ``sim`` the simulators run
in-process, :mod:`devices.sim.rig`), calibrates the rig
(:func:`core.acquisition.calibration.procedure.calibrate`: sphere, arm zero and tilt, white
reference) unless a calibration is given for reuse, plans the arm angles with the calibrated bench
(:func:`app.scan_estimate.schedule_scan`), creates the session with the calibration in it, and
hands back a :class:`ScanRun`: the generator to iterate plus a :meth:`ScanRun.close` that pauses the
scan and stops every device.
:func:`open_calibration` runs the calibration alone (``brdflab calibrate``, the GUI's
Calibrate page). Nothing here knows about Qt or terminals; the
caller drives the iteration (``brdflab scan`` with a progress bar, the GUI from a worker).

Checks happen before anything is connected, so a bad request costs no device time, and
every refusal is a :class:`core.errors.BrdflabError` with a one-line message.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import shutil
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Self

import numpy as np

from core import plans as plans_mod
from core.acquisition.arm_angles import ScanSchedule
from core.acquisition.calibration.files import RigCalibration, check_rig, read_calibration
from core.acquisition.calibration.procedure import (
    DEFAULT_ARM_ANGLES,
    Calibrated,
    CalibrationEvent,
    calibrate,
    residual_lines,
)
from core.acquisition.photo import AUTO, check_exposures
from core.acquisition.protocols import ScanDevices
from core.acquisition.scan import Event, scan
from core.acquisition.session import Session
from core.atomic import staging_folder
from core.errors import BrdflabError, ConfigError
from core.grid import Grid
from core.plans import Plan
from core.progress import Progress
from devices.cameras.sim_camera import load_material
from devices.config import RigConfig, load_rig
from devices.protocols import Clock

from .rig_link import RigLink, stop_axes, stop_note
from .scan_estimate import MIN_GAIN, MIN_SAMPLES, schedule_scan

#: Arm angle (degrees) for the white reference: the sphere fully lit, the light clear of
#: the lens (arm angle 0 puts the light in front of the camera).
REFERENCE_ANGLE_DEG = 20.0
#: ``exposures`` value that meters every arm angle (:func:`core.acquisition.scan.scan`).
AUTO_EXPOSURES = AUTO
#: ``exposures`` value that asks for the rig's exposure ladder by name (the default of a new
#: session; on resume it must be the session's bracket, as any other explicit bracket).
LADDER = "ladder"


class SessionStateError(BrdflabError):
    """The session folder is not in a state this request can use (finished, paused, absent)."""


class PlanMismatchError(ConfigError):
    """The plan asked for is not the plan the session measures."""


# ---------------------------------------------------------------------------------------------
# The run


class _RigRun:
    """What a scan and a calibration run share: a generator of events on a rig's devices.

    Subclasses are dataclasses with ``events``, ``link``, ``_owns_link`` and ``_closed``.
    """

    events: Iterator[Any]
    link: RigLink
    _owns_link: bool
    _closed: bool
    #: What :meth:`close` did to stop each axis (:func:`app.rig_link.stop_axes`): role ->
    #: None where stop went out, else why not. None until closed.
    stopped: dict[str, str | None] | None = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stop(self) -> None:
        """Stop every axis now (any thread; for an abort while a move is under way)."""
        self.link.stop_all()

    def close(self) -> None:
        """Close the generator (its clean-up runs: a scan marks its session ``paused``) and
        release the rig: closed with its simulators if this run connected it, else only
        stopped. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            close = getattr(self.events, "close", None)
            if close is not None:
                close()
        finally:
            self.stopped = _release(self.link, self._owns_link)


@dataclass
class ScanRun(_RigRun):
    """A scan ready to iterate. Use it as a context manager, or call :meth:`close`.

    Attributes
    ----------
    session : Session
    events : iterator of core.acquisition.scan events
        The :func:`core.acquisition.scan.scan` generator.
    schedule : ScanSchedule or None
        The planner's answer for a new session (None when resuming: the angles are the
        session's).
    resumed : bool
        The session existed before this run.
    done_before : int
        Arm angles the journal already had.
    link : RigLink
        The rig's devices.
    """

    session: Session
    events: Iterator[Event]
    link: RigLink
    schedule: ScanSchedule | None = None
    resumed: bool = False
    done_before: int = 0
    _owns_link: bool = field(default=True, repr=False)
    _closed: bool = field(default=False, repr=False)

    def __iter__(self) -> Iterator[Event]:
        return iter(self.events)

    @property
    def total(self) -> int:
        return len(self.session.angles_deg)

    def summary(self) -> dict[str, Any]:
        """Where the session stands (JSON-able); read it after the iteration."""
        again = Session.open(self.session.folder)
        done = len(again.finished())
        out: dict[str, Any] = {
            "session": str(again.folder),
            "state": again.state,
            "plan": again.info["plan"]["name"],
            "angles": len(again.angles_deg),
            "done": done,
            "done_before": self.done_before,
            "resumed": self.resumed,
            "calibration": (again.calibration.to_dict()["scale"] if again.calibration else None),
            "rig_calibration": (
                again.rig_calibration.to_dict() if again.rig_calibration is not None else None
            ),
        }
        if self.schedule is not None:
            out["schedule"] = self.schedule.summary()
        bins = again.folder / "bins.npz"
        if bins.is_file():
            with np.load(bins, allow_pickle=False) as z:
                measured = z["bins"]
            # Every bin the photos saw; the plan's coverage among them.
            out["measured_bins"] = int(measured.size)
            plan_mask = again.plan.bin_mask().ravel()
            out["plan_bins"] = int(np.count_nonzero(plan_mask))
            out["plan_bins_measured"] = int(np.count_nonzero(plan_mask[measured]))
        return out


def open_scan(
    rig: str | Path | RigLink,
    plan: str | Path | Plan | None,
    session_dir: str | Path,
    *,
    material: str | None = None,
    resume: bool = False,
    plans_folder: str | Path | None = None,
    grid: Grid | None = None,
    exposures: Sequence[float] | str | None = None,
    min_samples: int = MIN_SAMPLES,
    min_gain: int = MIN_GAIN,
    calibration: RigCalibration | str | Path | None = None,
    clock: Clock | None = None,
    log: Callable[[str], None] | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    on_link: Callable[[RigLink], None] | None = None,
) -> ScanRun:
    """Check the request, connect the rig, calibrate, plan, create or open the session.

    Parameters
    ----------
    rig : str, Path or RigLink
        ``"sim"`` (simulators in-process), a rig ``.toml`` file, or a connected
        :class:`RigLink` (the GUI's: stopped, not closed).
    plan : str, Path, Plan or None
        See :func:`core.plans.resolve_plan`; resuming, None (the session's) or the session's.
    session_dir : path
        A new (absent or empty) folder, or an existing session with ``resume=True``.
    material : str, keyword-only
        The simulated camera's sample: a MERL ``.binary`` path or an analytic spec
        (``"ggx(roughness=0.2)"``); default the rig's (resuming, the session's).
    resume : bool, keyword-only
        Go on with an unfinished session (required for any existing one).
    plans_folder, grid : keyword-only
        The plan folder; the grid of the built-in dense plan.
    exposures : sequence of float, "auto" or "ladder", keyword-only
        The bracket; default (None, or :data:`LADDER`) the rig's ladder; resuming, the session's
        (a bracket asked for must be it). ``"auto"`` meters every arm angle and is recorded in
        the session; the calibration and the time estimate then use the ladder.
    min_samples, min_gain : int, keyword-only
        As :func:`app.scan_estimate.schedule_scan` takes them.
    calibration : RigCalibration or path, keyword-only
        Reuse this rig's calibration (``brdflab calibrate``'s file, or another session's);
        default: calibrate first. Resuming keeps the session's own.
    clock : Clock, keyword-only
        For the drivers and simulators (a FakeClock: simulated motion takes no time).
    log, progress : callable, keyword-only
        A line for each setup step, and ``(what, done, total)`` of the long ones; raising from
        either aborts the setup (the GUI's worker does): devices closed, nothing left behind.
    on_link : callable(RigLink), keyword-only
        Gets the rig's link before it connects: a stop from another thread (the GUI's Abort)
        then reaches the axes the setup moves.

    Raises
    ------
    SessionStateError, PlanMismatchError, ConfigError, FormatError, DeviceError"""
    say = log or (lambda _line: None)
    req = _check_request(
        plan,
        Path(session_dir),
        material=material,
        resume=resume,
        plans_folder=plans_folder,
        grid=grid,
        exposures=exposures,
        min_samples=min_samples,
        min_gain=min_gain,
        calibration=calibration,
    )
    link, owns, config = _link(rig, req.material, clock)
    if on_link is not None:
        on_link(link)
    try:
        if config is not None:
            _check_against_rig(req, config)
        config, devices = _connect(link, owns, req.material, req.given, req.given_where, say)
        session, schedule = _prepared_session(req, link, config, devices, say, progress)
        done_before = len(session.finished())
        auto = session.info.get("exposure_mode") == AUTO_EXPOSURES
        events = scan(
            devices,
            session.bench,
            session.plan,
            session,
            calibration=session.calibration,
            exposures=AUTO_EXPOSURES if auto else session.exposures_s,
        )
    except BaseException:
        _say_stopped(say, _release(link, owns))  # the calibration moves the axes
        raise
    return ScanRun(
        session=session,
        events=events,
        link=link,
        schedule=schedule,
        resumed=req.existing is not None,
        done_before=done_before,
        _owns_link=owns,
    )


@dataclass(frozen=True)
class _Request:
    """A scan request checked against its folder, before any device is touched."""

    folder: Path
    plan: Plan
    #: The session to resume (None: a new one in ``folder``).
    existing: Session | None
    material: str | None
    #: The bracket asked for (None: the rig's ladder), metering (``auto``), the ladder by name.
    exposures: Sequence[float] | None
    auto: bool
    ladder: bool
    #: A calibration to reuse, and where it came from (for messages).
    given: RigCalibration | None
    given_where: str
    min_samples: int
    min_gain: int


def _check_request(
    plan: str | Path | Plan | None,
    folder: Path,
    *,
    material: str | None,
    resume: bool,
    plans_folder: str | Path | None,
    grid: Grid | None,
    exposures: Sequence[float] | str | None,
    min_samples: int,
    min_gain: int,
    calibration: RigCalibration | str | Path | None,
) -> _Request:
    """Everything :func:`open_scan` can refuse without the rig (one-line errors)."""
    ladder = isinstance(exposures, str) and exposures == LADDER
    if ladder:
        exposures = None
    auto = exposures is not None and check_exposures(exposures)
    for name, value in (("min_samples", min_samples), ("min_gain", min_gain)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{name} must be a whole number of at least 1, got {value!r}")
    existing = _existing_session(folder, resume=resume)
    given = None if calibration is None else read_calibration(calibration)
    if existing is not None:
        material = _resume_material(existing, material)
        if plan is not None:
            wanted = plans_mod.resolve_plan(plan, folder=plans_folder, grid=grid)
            if not plans_mod.same_plan(wanted, existing.plan):
                raise PlanMismatchError(
                    f"{folder}: plan {wanted.name} is not this session's plan "
                    f"{existing.plan.name}; resume without --plan or with the session's"
                )
        _check_bracket(existing, exposures, auto, ladder=ladder)
        if given is not None and existing.calibration is not None:
            before = existing.rig_calibration
            if before is None or before.to_dict() != given.to_dict():
                raise ConfigError(
                    f"{folder}: a resumed session keeps its own calibration; "
                    "resume without --calibration"
                )
        the_plan = existing.plan
    else:
        if plan is None:
            raise ConfigError("a new session needs a plan (--plan NAME or a .npz file)")
        the_plan = plans_mod.resolve_plan(plan, folder=plans_folder, grid=grid)
        if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
            raise SessionStateError(
                f"{folder}: exists and is not an empty folder or a session; pick a new one"
            )
    return _Request(
        folder=folder,
        plan=the_plan,
        existing=existing,
        material=material,
        exposures=None if auto else exposures,  # type: ignore[arg-type]
        auto=auto,
        ladder=ladder,
        given=given,
        given_where=_where(calibration),
        min_samples=min_samples,
        min_gain=min_gain,
    )


def _prepared_session(
    req: _Request,
    link: RigLink,
    config: RigConfig,
    devices: ScanDevices,
    say: Callable[[str], None],
    progress: Callable[[str, int, int], None] | None,
) -> tuple[Session, ScanSchedule | None]:
    """The session to scan into, calibrated: the one resumed, or a new one (with its schedule)."""
    session, schedule = req.existing, None
    if session is None:
        session, schedule = _new_session(req, link, devices, say, progress)
    if session.calibration is None:
        # A session created before its calibration finished (killed during it).
        cal = req.given or _measure(config, devices, session.folder, session.exposures_s, say)
        session.set_calibration(cal)
    return session, schedule


def _check_against_rig(req: _Request, config: RigConfig) -> None:
    """What the rig's config can refuse: another rig's session or calibration, its ladder."""
    if req.existing is not None:
        _check_rig(req.existing, config)
        if req.ladder:
            _check_bracket(req.existing, config.geometry.exposure_ladder_s, False)
    if req.given is not None:
        check_rig(req.given, config.name, where=req.given_where)


def _release(link: RigLink, owns: bool) -> dict[str, str | None]:
    """Stop every axis and, if this run connected the rig, close it; what the stop did."""
    return link.close() if owns else stop_axes(link.axes)


def _say_stopped(say: Callable[[str], None], report: dict[str, str | None]) -> None:
    """Tell the log what the stop after a failed setup did (nothing when no axis was up)."""
    note = stop_note(report)
    if note:
        with contextlib.suppress(Exception):  # the GUI's log may raise to abort: not now
            say(f"stopping the rig: {note}")


# ---------------------------------------------------------------------------------------------
# Steps of open_scan


def _connect(
    link: RigLink,
    owns: bool,
    material: str | None,
    given: RigCalibration | None,
    where: str,
    say: Callable[[str], None],
) -> tuple[RigConfig, ScanDevices]:
    """Connect a rig this run owns (or check the caller's is connected and set its sample),
    refuse a calibration of another rig, and name the devices the procedures drive."""
    if owns:
        say(f"connecting rig {link.source}…")
        link.connect()
    elif not link.connected:
        raise ConfigError("the rig is not connected; connect it first")
    elif material is not None:
        _use_material(link.camera, material)
    config = link.config
    if given is not None:
        check_rig(given, config.name, where=where)
    devices = ScanDevices(
        turntable=link.axes["turntable"], camera=link.camera, stage=link.axes.get("stage")
    )
    return config, devices


def _where(source: object) -> str:
    """How an error names a calibration: its file or folder, or just "calibration"."""
    return "calibration" if isinstance(source, RigCalibration) else str(source)


def _check_bracket(
    session: Session,
    exposures: Sequence[float] | str | None,
    auto: bool,
    *,
    ladder: bool = False,
) -> None:
    """A resumed session keeps its bracket; asking for another one is an error, not ignored.

    ``ladder`` (the rig's ladder asked for by name) is refused here for a metered session; the
    caller compares it with a fixed bracket once the rig's ladder is known.
    """
    metered = session.info.get("exposure_mode") == AUTO_EXPOSURES
    if exposures is None:
        if ladder and metered:
            raise ConfigError(
                f"{session.folder}: a resumed session keeps its bracket (auto); "
                "resume without --exposures"
            )
        return
    same = metered if auto else not metered and [float(t) for t in exposures] == session.exposures_s
    if not same:
        have = "auto" if metered else ",".join(f"{t:g}" for t in session.exposures_s) + " s"
        raise ConfigError(
            f"{session.folder}: a resumed session keeps its bracket ({have}); "
            "resume without --exposures"
        )


def _existing_session(folder: Path, *, resume: bool) -> Session | None:
    """The session in ``folder`` if there is one and this request may go on with it."""
    if not (folder / "session.json").is_file():
        if resume:
            if any(folder.parent.glob(f"{_staging_prefix(folder)}*")):
                # Killed while calibrating: the session is created only after calibration.
                raise SessionStateError(
                    f"{folder}: no session to resume: the scan stopped while calibrating, "
                    "before its first arm angle; start it again without --resume"
                )
            raise SessionStateError(f"{folder}: no session to resume (no session.json)")
        return None
    session = Session.open(folder)
    done, total = len(session.finished()), len(session.angles_deg)
    if session.state == "finished" and done >= total:
        if resume:
            return session  # nothing left to measure: the scan only rebuilds bins.npz
        raise SessionStateError(
            f"{folder}: this session is finished ({done} arm angles); reconstruct it "
            "(brdflab reconstruct) or scan into a new folder"
        )
    if not resume:
        raise SessionStateError(
            f"{folder}: an unfinished session ({session.state}, {done} of {total} arm angles "
            "done); add --resume to go on with it"
        )
    return session


def _resume_material(session: Session, material: str | None) -> str | None:
    """Resuming photographs what the session started with; another material is an error."""
    before = session.info.get("material", {}).get("spec")
    if material is not None and before is not None and material.strip() != before:
        raise ConfigError(
            f"{session.folder}: this session measures {before!r}, not {material!r}; "
            "resume without --material"
        )
    return before if material is None else material


def _link(
    rig: str | Path | RigLink, material: str | None, clock: Clock | None
) -> tuple[RigLink, bool, RigConfig | None]:
    """The rig's devices, not yet connected unless the caller's; whether the run owns them;
    the rig's configuration when known before connecting."""
    if isinstance(rig, RigLink):
        return rig, False, rig.config
    config = load_rig(rig)
    if material is not None:
        config = _with_material(config, material)
    # The drivers turn every pymodbus failure into one clear error; its own log is noise.
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    return RigLink(str(rig), config=config, clock=clock), True, config


def _with_material(config: RigConfig, material: str) -> RigConfig:
    camera = config.roles["camera"]
    if camera.driver != "sim":
        raise ConfigError(
            f"--material sets the simulated camera's sample; rig {config.name}'s camera is "
            f"{camera.driver!r}"
        )
    try:  # named here, not later as the rig file's camera.material
        load_material(material)
    except BrdflabError as err:
        raise ConfigError(f"--material {material.strip()!r}: {err}") from None
    return config.with_settings("camera", material=material.strip())


def _use_material(camera: Any, material: str) -> None:
    if getattr(camera, "material", None) == material:
        return
    if not hasattr(camera, "set_material"):
        raise ConfigError("a material can be chosen for the simulated camera only")
    camera.set_material(material)


def _check_rig(session: Session, config: RigConfig | None) -> None:
    before = session.info.get("rig", {}).get("name")
    if config is not None and before and before != config.name:
        raise ConfigError(
            f"{session.folder}: this session was measured on rig {before!r}, not {config.name!r}"
        )


def _new_session(
    req: _Request,
    link: RigLink,
    devices: ScanDevices,
    say: Callable[[str], None],
    progress: Callable[[str, int, int], None] | None,
) -> tuple[Session, ScanSchedule]:
    """Calibrate (unless a calibration is given), plan the arm angles, create the session."""
    folder, plan, material, given = req.folder, req.plan, req.material, req.given
    config = link.config
    geometry = config.geometry
    nominal = geometry.bench()
    bracket = tuple(float(t) for t in (req.exposures or geometry.exposure_ladder_s))
    # Calibrate before planning, so that the arm angles are planned on the bench as it is.
    # The folder must stay empty until the session is created: the calibration's files go
    # to a hidden sibling first and move in afterwards (same filesystem: renames).
    parent = folder.parent
    parent.mkdir(parents=True, exist_ok=True)
    staging = None
    try:
        if given is not None:
            cal = given
            say("using the given rig calibration (not re-measured)")
            for line in residual_lines(cal):
                say(f"  {line}")
        else:
            staging = staging_folder(parent, _staging_prefix(folder))
            cal = _measure(config, devices, staging, bracket, say)
        say(f"planning arm angles for plan {plan.name} ({np.unique(plan.bins).size:,} bins)…")
        schedule = schedule_scan(
            config,
            plan,
            bench=cal.bench(nominal),
            start_deg=float(devices.turntable.position()),
            exposures_s=bracket,
            min_samples=req.min_samples,
            min_gain=req.min_gain,
            progress=None if progress is None else partial(progress, "planning arm angles"),
        )
        if schedule.angles_deg.size == 0:
            if req.min_gain > 1:
                raise ConfigError(
                    f"min_gain {req.min_gain}: no arm angle of rig {config.name} adds that many "
                    f"bin-samples to plan {plan.name}; lower it"
                )
            raise ConfigError(f"no arm angle of rig {config.name} sees a bin of plan {plan.name}")
        spec = material or config.roles["camera"].settings.get("material")
        notes: dict[str, Any] = {}
        if spec is not None:
            notes = {"name": Path(spec).stem if spec.endswith(".binary") else spec, "spec": spec}
        session = Session.create(
            folder,
            bench=nominal,
            plan=plan,
            angles_deg=schedule.angles_deg.tolist(),
            exposures_s=bracket,
            calibration=cal,
            rig=config.snapshot(),
            material=notes,
            options=config.binning(plan),
        )
        if staging is not None:
            for sub in ("raw", "hdr"):
                for f in sorted((staging / sub).glob("*")):
                    f.replace(session.folder_of(sub) / f.name)
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    if req.auto:
        session.update(exposure_mode=AUTO_EXPOSURES)
    return session, schedule


def _staging_prefix(folder: Path) -> str:
    """Name prefix of the hidden sibling a new session's calibration is staged in."""
    return f".{folder.name}.calibrating-"


def _measure(
    config: RigConfig,
    devices: ScanDevices,
    directory: Path,
    exposures: Sequence[float],
    say: Callable[[str], None],
) -> RigCalibration:
    """Run the calibration procedure on the connected rig; log its steps and residuals."""
    say("calibrating the rig (sphere outline, arm zero and tilt, white reference)…")
    cal = None
    for ev in _calibration_events(config, devices, directory, exposures):
        if isinstance(ev, Progress) and ev.done < ev.total:
            say(f"  {ev.message}…")
        elif isinstance(ev, Calibrated):
            cal = ev.calibration
    assert cal is not None
    for line in residual_lines(cal):
        say(f"  {line}")
    return cal


def _calibration_events(
    config: RigConfig,
    devices: ScanDevices,
    directory: Path,
    exposures: Sequence[float],
    *,
    arm_angles_deg: Sequence[float] = DEFAULT_ARM_ANGLES,
    sphere_angle_deg: float = REFERENCE_ANGLE_DEG,
    intrinsics: RigCalibration | None = None,
) -> Iterator[CalibrationEvent]:
    """:func:`core.acquisition.calibration.procedure.calibrate` with the rig's geometry; the
    result names the rig."""
    geometry = config.geometry
    with_reference = devices.stage is not None and geometry.stage_reference_mm is not None
    limits = geometry.limits.get("turntable")
    if limits is not None:  # a narrower arm than the default views allow: use what it reaches
        arm_angles_deg = [a for a in arm_angles_deg if limits.low <= a <= limits.high]
    events = calibrate(
        devices,
        geometry.bench(),
        directory=directory,
        exposures_s=exposures,
        arm_angles_deg=arm_angles_deg,
        sphere_angle_deg=sphere_angle_deg,
        albedo=geometry.reference_albedo,
        reference_mm=geometry.stage_reference_mm if with_reference else None,
        sample_mm=geometry.stage_sample_mm if with_reference else None,
        intrinsics=intrinsics,
    )
    try:
        for ev in events:
            if isinstance(ev, Calibrated):
                ev = Calibrated(dataclasses.replace(ev.calibration, rig=config.name))
            yield ev
    finally:
        events.close()


# ---------------------------------------------------------------------------------------------
# The calibration alone


@dataclass
class CalibrationRun(_RigRun):
    """A calibration ready to iterate. Use it as a context manager, or call :meth:`close`.

    Attributes
    ----------
    events : iterator of core.acquisition.calibration.procedure events
        :class:`core.acquisition.calibration.procedure.CalibrationImage`,
        :class:`~core.progress.Progress` and last
        :class:`~core.acquisition.calibration.procedure.Calibrated` (whose calibration names the
        rig).
    link : RigLink
    directory : Path
        Where the raw brackets and HDR images go.
    calibration : RigCalibration or None
        The result, once the iteration has passed
        :class:`~core.acquisition.calibration.procedure.Calibrated`.
    """

    events: Iterator[CalibrationEvent]
    link: RigLink
    directory: Path
    calibration: RigCalibration | None = None
    _owns_link: bool = field(default=True, repr=False)
    _closed: bool = field(default=False, repr=False)

    def __iter__(self) -> Iterator[CalibrationEvent]:
        for ev in self.events:
            if isinstance(ev, Calibrated):
                self.calibration = ev.calibration
            yield ev


def open_calibration(
    rig: str | Path | RigLink,
    directory: str | Path,
    *,
    material: str | None = None,
    exposures: Sequence[float] | None = None,
    arm_angles_deg: Sequence[float] = DEFAULT_ARM_ANGLES,
    sphere_angle_deg: float = REFERENCE_ANGLE_DEG,
    intrinsics: RigCalibration | str | Path | None = None,
    clock: Clock | None = None,
    log: Callable[[str], None] | None = None,
) -> CalibrationRun:
    """Connect the rig and set up :func:`core.acquisition.calibration.procedure.calibrate` on it.

    Parameters
    ----------
    rig : str, Path or RigLink
        ``"sim"``, a rig file, or a connected :class:`RigLink` (stopped, not closed, by
        :meth:`CalibrationRun.close`).
    directory : path
        Work folder for the raw brackets and HDR images (created; may hold earlier files,
        which same-named views overwrite).
    material : str, keyword-only
        The simulated camera's sample (a glossy one gives the sharpest highlight).
    exposures : sequence of float, keyword-only
        The bracket; default the rig's exposure ladder.
    arm_angles_deg, sphere_angle_deg : keyword-only
        See :func:`core.acquisition.calibration.procedure.calibrate`.
    intrinsics : RigCalibration or path, keyword-only
        Take the intrinsics from this calibration (same rig).
    clock : Clock, keyword-only
    log : callable, keyword-only

    Returns
    -------
    CalibrationRun
    """
    say = log or (lambda _line: None)
    folder = Path(directory)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"{folder}: exists and is not a folder")
    given = None if intrinsics is None else read_calibration(intrinsics)
    link, owns, config = _link(rig, material, clock)
    try:
        if config is not None and given is not None:
            check_rig(given, config.name, where=_where(intrinsics))
        config, devices = _connect(link, owns, material, given, _where(intrinsics), say)
        folder.mkdir(parents=True, exist_ok=True)
        bracket = tuple(float(t) for t in (exposures or config.geometry.exposure_ladder_s))
        events = _calibration_events(
            config,
            devices,
            folder,
            bracket,
            arm_angles_deg=arm_angles_deg,
            sphere_angle_deg=sphere_angle_deg,
            intrinsics=given,
        )
    except BaseException:
        _say_stopped(say, _release(link, owns))
        raise
    return CalibrationRun(events=events, link=link, directory=folder, _owns_link=owns)
