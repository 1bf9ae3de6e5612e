"""The Scan page's source: :func:`app.scan_runner.open_scan` and core.acquisition.scan's events.

:func:`scan_source` is what the Scan page calls. It is cheap (the page builds one just to show
its label); the rig is connected, the session created or resumed and the white reference
measured inside :meth:`CoreScan.events`, which a worker iterates, so none of it runs on the GUI
thread. core.acquisition.scan's events become :class:`ScanEvent` events: a ``binned`` event carries
the bins whose running means (``Binned.accumulator``) changed with that arm angle and the arm
angle's merged HDR frame (the EXR the journal names, tone-mapped here on the worker thread), and
the last event carries the session's measured table (trimmed means).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from core.acquisition.hdr import read_exr
from core.acquisition.scan import Binned, Captured, Moved, Skipped
from core.acquisition.session import Session, measured_table
from core.plans import Plan
from core.progress import Progress

from ..rig_link import RigLink, stop_axes
from ..scan_runner import ScanRun, open_scan
from .images import hdr_rgb8

#: The simulated rig's sample material (resources/rigs/sim.toml).
DEFAULT_MATERIAL = "ggx(roughness=0.2,fresnel=gold)"


@dataclass
class ScanEvent:
    """One step of a scan, as the page understands it.

    Attributes
    ----------
    kind
        ``log`` (a line for the log), ``moved`` (the arm reached ``arm_angle``), ``binned``
        (``bins`` got ``values``), ``finished``.
    done, total
        Progress in arm angles; ``total`` 0 while unknown.
    bins
        Flat bin indices (int64, (k,)) of a ``binned`` event.
    values
        Their BRDF values, (3, k), NaN for channels not measured.
    """

    kind: str
    message: str = ""
    done: int = 0
    total: int = 0
    arm_angle: float | None = None
    bins: np.ndarray | None = None
    values: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class ScanSource(Protocol):
    """What the Scan page runs: ``events(worker)`` is the generator a worker iterates.

    ``session`` is the folder the scan records into (None for a source without one).
    """

    label: str
    plan: Plan
    session: Path | None

    def events(self, worker: Any) -> Iterator[ScanEvent]: ...


def hdr_frame(session: Session, index: int) -> dict[str, Any]:
    """The merged HDR frame of arm angle ``index`` as the journal names it, tone-mapped
    (``hdr_rgb8``: uint8 (H, W, 3)) with its ``hdr_path``; empty when there is none."""
    entry = session.finished().get(index)
    rel = entry.get("hdr") if entry else None
    if not rel:
        return {}
    path = session.folder / rel
    radiance, _meta = read_exr(path)
    return {"hdr_rgb8": hdr_rgb8(radiance), "hdr_path": path}


class CoreScan:
    """A scan of ``plan`` into a session folder on a rig (see :func:`scan_source`)."""

    def __init__(
        self,
        plan: Plan,
        *,
        rig: str | Path | RigLink | None,
        material: str | None,
        session: str | Path | None,
        resume: bool = False,
        clock: Any = None,
        plans_folder: str | None = None,
        calibration: Any = None,
    ) -> None:
        self.plan = plan
        #: An accepted rig calibration for a new session (None: the runner calibrates).
        self.calibration = calibration
        self.rig = rig if rig is not None else "sim"
        self.material = material or None
        self.session = Path(session) if session is not None else None
        self.resume = resume
        self.clock = clock
        self.plans_folder = plans_folder
        self._run: ScanRun | None = None
        #: The rig's link once the runner has one (before the setup moves anything).
        self._link: RigLink | None = None
        name = self.rig.source if isinstance(self.rig, RigLink) else str(self.rig)
        where = f", session {self.session}" if self.session else ""
        what = "resume" if resume else "scan"
        self.label = (
            f"core.acquisition.scan ({what}) on rig <b>{name}</b>: plan {plan.name}, "
            f"material {self.material or 'the rig’s'}{where}"
        )

    def stop(self) -> None:
        """Stop the rig's axes (an abort callback; any thread), during the setup too."""
        if self._run is not None:
            self._run.stop()
        elif self._link is not None:
            stop_axes(self._link.axes)

    def events(self, worker: Any) -> Iterator[ScanEvent]:
        """Set up, then translate core.acquisition.scan's events; the run closes however this
        ends."""
        if self.session is None:
            raise ValueError("choose a session folder first")
        resume = self.resume or (self.session / "session.json").is_file()
        extra: dict[str, Any] = {}
        if self.calibration is not None and not resume:
            extra["calibration"] = self.calibration
        self._run = open_scan(
            self.rig,
            None if resume else self.plan,
            self.session,
            material=None if resume else self.material,
            resume=resume,
            plans_folder=self.plans_folder,
            clock=self.clock,
            log=lambda line: _checked(worker, ScanEvent("log", line)),
            progress=lambda what, done, total: _setup_progress(worker, what, done, total),
            on_link=lambda link: setattr(self, "_link", link),
            **extra,
        )
        with self._run as run:
            total = run.total
            grid = run.session.grid
            seen = np.zeros((3, grid.size), dtype=np.int32)
            done = run.done_before
            yield ScanEvent("log", f"session {run.session.folder}: {total} arm angles", done, total)
            for ev in run:
                if isinstance(ev, Skipped):
                    yield ScanEvent("log", f"arm {ev.angle_deg:.1f}° already measured", done, total)
                elif isinstance(ev, Moved):
                    yield ScanEvent(
                        "moved",
                        f"arm at {ev.actual_deg:.2f}°",
                        done,
                        total,
                        arm_angle=ev.actual_deg,
                    )
                elif isinstance(ev, Captured):
                    yield ScanEvent("log", f"{len(ev.frames)} raw frames captured", done, total)
                elif isinstance(ev, Binned):
                    acc = ev.accumulator  # shared with the scan: read it before the next step
                    changed = np.flatnonzero(np.any(acc.count != seen, axis=0))
                    seen = acc.count.copy()
                    values = acc.mean().reshape(3, -1)[:, changed]
                    try:
                        frame = hdr_frame(run.session, ev.index)
                    except Exception as err:  # a preview: the scan goes on without it
                        frame = {}
                        yield ScanEvent("log", f"no HDR preview: {err}", done, total)
                    yield ScanEvent(
                        "binned",
                        f"{ev.samples:,} samples at arm {ev.angle_deg:.1f}°; "
                        f"{ev.plan_measured:,} of the plan's {ev.plan_bins:,} bins measured",
                        done + 1,
                        total,
                        arm_angle=ev.angle_deg,
                        bins=changed,
                        values=values,
                        extra=frame,
                    )
                elif isinstance(ev, Progress):
                    done = ev.done
                    yield ScanEvent("progress", "", done, total, extra={"eta_s": ev.eta_s})
            session = run.session
            table = measured_table(session)
        yield ScanEvent(
            "finished",
            f"scan finished: {len(session.finished())} arm angles in {session.folder}",
            total,
            total,
            extra={"session": session.folder, "info": dict(session.info), "measured": table},
        )


def scan_source(plan: Plan, *, rig: Any = None, material: str | None = None, **kw: Any) -> CoreScan:
    """The Scan page's source over the real scan procedure.

    Parameters
    ----------
    plan : Plan
    rig : RigLink, str or None, keyword-only
        The GUI's connected rig (used, not closed), or ``"sim"`` / a rig file to connect
        for this scan only.
    material : str, keyword-only
        The simulated camera's sample.
    **kw
        ``session`` (folder), ``resume``, ``clock``, ``plans_folder``, ``calibration``
        (an accepted ``RigCalibration`` for a new session).
    """
    kw.setdefault("session", None)
    return CoreScan(plan, rig=rig, material=material, **kw)


def _checked(worker: Any, event: ScanEvent) -> None:
    """Report a setup event, then end the setup here if the operator aborted (or wait if paused).

    The setup (calibration, planning) is one plain call, not a generator: its callbacks are
    where an abort can land before the first arm angle.
    """
    worker.report(event)
    worker.check()


def _setup_progress(worker: Any, what: str, done: int, total: int) -> None:
    """A long setup step's progress: a log line every tenth of it, an abort check each call."""
    step = max(1, total // 10)
    if done == total or done % step == 0:
        worker.report(ScanEvent("log", f"{what}: {done}/{total}"))
    worker.check()
