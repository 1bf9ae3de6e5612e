"""Set up a scan of a session on a rig: one runner for the command line and the GUI.

:func:`open_scan` does everything between "here is a rig, a plan and a folder" and the
:func:`core.scan.scan` generator: it checks the request against the folder (a new session,
or one to resume with the same plan), connects the rig (for ``sim`` the simulators run
in-process, :mod:`devices.sim.rig`), plans the arm angles (:func:`core.scan_planner.plan_scan`),
creates the session, photographs the white reference if the session has no calibration yet,
and hands back a :class:`ScanRun`: the generator to iterate plus a :meth:`ScanRun.close`
that pauses the scan and stops every device. Nothing here knows about Qt or terminals; the
caller drives the iteration (``brdflab scan`` with a progress bar, the GUI from a worker).

Checks happen before anything is connected, so a bad request costs no device time, and
every refusal is a :class:`core.errors.BrdflabError` with a one-line message.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core import plans as plans_mod
from core.errors import BrdflabError, ConfigError
from core.grid import Grid
from core.plans import Plan
from core.radiometry import Calibration
from core.scan import Event, ScanDevices, measure_reference, scan
from core.scan_planner import ScanSchedule, Timing, plan_scan
from core.session import Session
from devices.config import RigConfig, load_rig
from devices.protocols import Clock

from .rig_link import RigLink

#: Arm angle (degrees) for the white reference: the sphere fully lit, the light clear of
#: the lens (arm angle 0 puts the light in front of the camera).
REFERENCE_ANGLE_DEG = 20.0
#: The built-in plan that needs no file: every valid bin of the grid.
DENSE = "dense"


class SessionStateError(BrdflabError):
    """The session folder is not in a state this request can use (finished, paused, absent)."""


class PlanMismatchError(ConfigError):
    """The plan asked for is not the plan the session measures."""


# ---------------------------------------------------------------------------------------------
# Plans


def resolve_plan(
    spec: str | Path | Plan, *, folder: str | Path | None = None, grid: Grid | None = None
) -> Plan:
    """A ``--plan`` argument as a :class:`Plan`.

    Parameters
    ----------
    spec : str, Path or Plan
        A plan, a path to a ``.npz``, a name in the plan folder, or ``"dense"`` (built now
        when the plan folder has no plan of that name).
    folder : path, keyword-only
        Plan folder override.
    grid : Grid, keyword-only
        Grid of the built-in dense plan (default MERL's); an error with any other plan,
        whose file fixes its grid.
    """
    if isinstance(spec, Plan):
        return spec
    try:
        path = plans_mod.resolve(spec, folder=folder)
    except ConfigError:
        if str(spec) != DENSE:
            raise
        return plans_mod.dense(grid or Grid())
    if grid is not None:
        raise ConfigError(f"--grid goes only with the built-in dense plan, not with {path}")
    return plans_mod.load(path)


def same_plan(a: Plan, b: Plan) -> bool:
    """Whether two plans measure the same (bin, channel) pairs on the same grid."""
    if a.grid != b.grid:
        return False
    return bool(np.array_equal(a.channel_mask(), b.channel_mask()))


# ---------------------------------------------------------------------------------------------
# The run


@dataclass
class ScanRun:
    """A scan ready to iterate. Use it as a context manager, or call :meth:`close`.

    Attributes
    ----------
    session : Session
    events : iterator of core.scan events
        The :func:`core.scan.scan` generator.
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

    def __enter__(self) -> ScanRun:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def total(self) -> int:
        return len(self.session.angles_deg)

    def stop(self) -> None:
        """Stop every axis now (any thread; for an abort while a move is under way)."""
        self.link.stop_all()

    def close(self) -> None:
        """Pause the scan (the generator's clean-up marks the session) and release the rig.

        A rig this run connected is closed with its simulators; a rig the caller passed in
        is only stopped. Idempotent.
        """
        if self._closed:
            return
        self._closed = True
        try:
            close = getattr(self.events, "close", None)
            if close is not None:
                close()
        finally:
            if self._owns_link:
                self.link.close()
            else:
                self.link.stop_all()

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
        }
        if self.schedule is not None:
            out["schedule"] = self.schedule.summary()
        bins = again.folder / "bins.npz"
        if bins.is_file():
            with np.load(bins, allow_pickle=False) as z:
                out["measured_bins"] = int(z["bins"].size)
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
    exposures: Sequence[float] | None = None,
    min_samples: int = 4,
    clock: Clock | None = None,
    log: Callable[[str], None] | None = None,
) -> ScanRun:
    """Check the request, connect the rig, plan, create or open the session, calibrate.

    Parameters
    ----------
    rig : str, Path or RigLink
        ``"sim"`` (simulators in-process), a rig ``.toml`` file, or an already connected
        :class:`RigLink` (the GUI's), which the run stops but does not close.
    plan : str, Path, Plan or None
        The plan (see :func:`resolve_plan`). When resuming it may be None (the session's);
        given, it must match the session's.
    session_dir : path
        A new (absent or empty) folder, or an existing session with ``resume=True``.
    material : str, keyword-only
        The simulated camera's sample: a MERL ``.binary`` path or an analytic spec such as
        ``"ggx(roughness=0.2,fresnel=gold)"``. Default: the rig's (or, resuming, the
        session's).
    resume : bool, keyword-only
        Go on with an unfinished session. Required for any existing session.
    plans_folder : path, keyword-only
    grid : Grid, keyword-only
        Grid of the built-in dense plan.
    exposures : sequence of float, keyword-only
        The bracket; default the rig's exposure ladder (resuming: the session's).
    min_samples : int, keyword-only
        Samples per bin the planner aims for.
    clock : Clock, keyword-only
        For the drivers and simulators (a FakeClock: simulated motion takes no time).
    log : callable, keyword-only
        Receives a line for each setup step ("planning arm angles…").

    Returns
    -------
    ScanRun

    Raises
    ------
    SessionStateError, PlanMismatchError, ConfigError, FormatError, DeviceError
    """
    say = log or (lambda _line: None)
    folder = Path(session_dir)
    existing = _existing_session(folder, resume=resume)
    if existing is not None:
        material = _resume_material(existing, material)
        if plan is not None:
            wanted = resolve_plan(plan, folder=plans_folder, grid=grid)
            if not same_plan(wanted, existing.plan):
                raise PlanMismatchError(
                    f"{folder}: plan {wanted.name} is not this session's plan "
                    f"{existing.plan.name}; resume without --plan or with the session's"
                )
        the_plan = existing.plan
    else:
        if plan is None:
            raise ConfigError("a new session needs a plan (--plan NAME or a .npz file)")
        the_plan = resolve_plan(plan, folder=plans_folder, grid=grid)
        if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
            raise SessionStateError(
                f"{folder}: exists and is not an empty folder or a session; pick a new one"
            )

    link, owns = _link(rig, material, clock)
    try:
        if existing is not None:
            _check_rig(existing, link.config)
        if owns:
            say(f"connecting rig {link.source}…")
            link.connect()
        elif not link.connected:
            raise ConfigError("the rig is not connected; connect it first")
        elif material is not None:
            _use_material(link.camera, material)
        devices = ScanDevices(
            turntable=link.axes["turntable"], camera=link.camera, stage=link.axes.get("stage")
        )
        schedule = None
        session = existing
        if session is None:
            session, schedule = _new_session(
                folder, link, devices, the_plan, material, exposures, min_samples, say
            )
        if session.calibration is None:
            _calibrate(session, link.config, devices, say)
        done_before = len(session.finished())
        events = scan(
            devices,
            session.bench,
            session.plan,
            session,
            calibration=session.calibration,
            exposures=session.exposures_s,
        )
    except BaseException:
        if owns:
            link.close()
        raise
    return ScanRun(
        session=session,
        events=events,
        link=link,
        schedule=schedule,
        resumed=existing is not None,
        done_before=done_before,
        _owns_link=owns,
    )


# ---------------------------------------------------------------------------------------------
# Steps of open_scan


def _existing_session(folder: Path, *, resume: bool) -> Session | None:
    """The session in ``folder`` if there is one and this request may go on with it."""
    if not (folder / "session.json").is_file():
        if resume:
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
) -> tuple[RigLink, bool]:
    """The rig's devices, not yet connected unless the caller's; whether the run owns them."""
    if isinstance(rig, RigLink):
        return rig, False
    config = load_rig(rig)
    if material is not None:
        config = _with_material(config, material)
    # The drivers turn every pymodbus failure into one clear error; its own log is noise.
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    return RigLink(str(rig), config=config, clock=clock), True


def _with_material(config: RigConfig, material: str) -> RigConfig:
    camera = config.roles["camera"]
    if camera.driver != "sim":
        raise ConfigError(
            f"--material sets the simulated camera's sample; rig {config.name}'s camera is "
            f"{camera.driver!r}"
        )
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
    folder: Path,
    link: RigLink,
    devices: ScanDevices,
    plan: Plan,
    material: str | None,
    exposures: Sequence[float] | None,
    min_samples: int,
    say: Callable[[str], None],
) -> tuple[Session, ScanSchedule]:
    config = link.config
    geometry = config.geometry
    bench = geometry.bench()
    bracket = tuple(float(t) for t in (exposures or geometry.exposure_ladder_s))
    limits = geometry.limits["turntable"]
    speed = float(config.roles["turntable"].settings.get("speed_deg_s", Timing.speed_deg_s))
    say(f"planning arm angles for plan {plan.name} ({np.unique(plan.bins).size:,} bins)…")
    schedule = plan_scan(
        bench,
        plan,
        limits_deg=(limits.low, limits.high),
        min_samples=min_samples,
        start_deg=float(devices.turntable.position()),
        timing=Timing(speed_deg_s=speed, exposures_s=bracket),
    )
    if schedule.angles_deg.size == 0:
        raise ConfigError(f"no arm angle of rig {config.name} sees a bin of plan {plan.name}")
    spec = material or config.roles["camera"].settings.get("material")
    notes: dict[str, Any] = {}
    if spec is not None:
        notes = {"name": Path(spec).name if spec.endswith(".binary") else spec, "spec": spec}
    session = Session.create(
        folder,
        bench=bench,
        plan=plan,
        angles_deg=schedule.angles_deg.tolist(),
        exposures_s=bracket,
        rig=config.snapshot(),
        material=notes,
    )
    return session, schedule


def _calibrate(
    session: Session, config: RigConfig, devices: ScanDevices, say: Callable[[str], None]
) -> None:
    geometry = config.geometry
    if devices.stage is None or geometry.stage_reference_mm is None:
        # Without a sample changer the white reference cannot be put in view: values are
        # then relative (scale 1), and the session says so.
        say("no stage with a white reference position: BRDF values stay uncalibrated")
        session.set_calibration(Calibration(np.ones(3), residuals={"uncalibrated": True}))
        return
    say("measuring the white reference…")
    cal = measure_reference(
        devices,
        session.bench,
        session,
        albedo=geometry.reference_albedo,
        angle_deg=REFERENCE_ANGLE_DEG,
        exposures=session.exposures_s,
        reference_mm=geometry.stage_reference_mm,
        sample_mm=geometry.stage_sample_mm,
    )
    say("radiometric scale " + ", ".join(f"{k:.4g}" for k in cal.scale))
