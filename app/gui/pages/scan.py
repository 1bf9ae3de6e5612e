"""Scan: start / pause / resume / abort; progress and ETA; a log; the current HDR frame; the
table filling live (θh × θd slice and lit sphere)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import (
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPlainTextEdit,
    QProgressBar,
    QPushButton,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from core.brdf import TabulatedBrdf
from core.output import preview
from devices.config import is_simulated

from ...rig_link import RigLink
from ..images import ImagePane, SlicePane, sphere_rgb8
from ..scan_source import DEFAULT_MATERIAL, ScanEvent, ScanSource, scan_source
from ..state import AppState
from ..user_folders import stamped_folder
from ..workers import Worker, WorkerPool
from .base import Page

#: Shortest gap between two preview renders (ms): the bins fill faster than that is useful.
PREVIEW_MS = 400


def render_preview(values: np.ndarray, size: int = 192) -> tuple[np.ndarray, np.ndarray]:
    """Slice and lit sphere of a table still filling (worker-safe)."""
    table = TabulatedBrdf(values)
    return preview.slice_rgb8(values), sphere_rgb8(table, size=size, partial=True)


def format_eta(seconds: float | None) -> str:
    if seconds is None or not np.isfinite(seconds):
        return "ETA —"
    m, s = divmod(round(seconds), 60)
    return f"ETA {m:d}:{s:02d}"


def default_session_folder(plan_name: str) -> Path:
    """A fresh folder for a scan's session, under the user data folder's ``sessions``."""
    return stamped_folder("sessions", plan_name)


def _finished_session(folder: Path) -> bool:
    """Whether ``folder`` holds a session whose scan finished (session.json says so)."""
    import json

    try:
        info = json.loads((folder / "session.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(info, dict) and info.get("state") == "finished"


class ScanPage(Page):
    title = "4 · Scan"

    def __init__(self, state: AppState, pool: WorkerPool, parent: QWidget | None = None) -> None:
        super().__init__(state, pool, parent)
        self.source_label = QLabel()
        self.source_label.setWordWrap(True)
        self.material = QLineEdit(DEFAULT_MATERIAL)
        self.material.setToolTip(
            "the simulated camera's sample: a core.materials.models spec or a MERL .binary file"
        )
        self.session_dir = QLineEdit()
        self.session_dir.setToolTip(
            "a new folder for this scan's session, or an unfinished session to resume"
        )
        form = QFormLayout()
        form.addRow("Source:", self.source_label)
        form.addRow("Session folder:", self.session_dir)
        form.addRow("Material (simulated camera):", self.material)
        self.form = form
        self.body.addLayout(form)

        self.start_button = QPushButton("Start")
        self.pause_button = QPushButton("Pause")
        self.resume_button = QPushButton("Resume")
        self.abort_button = QPushButton("Abort")
        self.start_button.clicked.connect(self.start)
        self.pause_button.clicked.connect(self.pause)
        self.resume_button.clicked.connect(self.resume)
        self.abort_button.clicked.connect(self.abort)
        self.progress = QProgressBar()
        self.progress.setFormat("%v / %m arm angles")
        self.eta = QLabel(format_eta(None))
        row = QHBoxLayout()
        for b in (self.start_button, self.pause_button, self.resume_button, self.abort_button):
            row.addWidget(b)
        row.addWidget(self.progress, 1)
        row.addWidget(self.eta)
        self.body.addLayout(row)

        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumBlockCount(2000)
        self.slice = SlicePane()
        self.sphere = ImagePane("lit sphere of the bins so far")
        self.frame = ImagePane("current HDR frame (log tone-mapped)")
        log_box = QWidget()
        lay = QVBoxLayout(log_box)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(QLabel("<b>Log</b>"))
        lay.addWidget(self.log)
        split = QSplitter()
        split.addWidget(log_box)
        split.addWidget(self.slice)
        split.addWidget(self.sphere)
        split.addWidget(self.frame)
        split.setSizes([280, 330, 240, 260])
        self.body.addWidget(split, 1)

        self.worker: Worker | None = None
        self.scan_source: ScanSource | None = None
        #: The session's measured table, from a real scan's last event.
        self.measured: TabulatedBrdf | None = None
        self.values: np.ndarray | None = None
        self.filled = 0
        self._dirty = False
        self._started = 0.0
        self._paused_at: float | None = None
        self._paused_total = 0.0
        self.previews = 0  # renders shown, for tests and the curious
        self.frames = 0  # HDR frames shown
        self.preview_timer = QTimer(self)
        self.preview_timer.setInterval(PREVIEW_MS)
        self.preview_timer.timeout.connect(self._maybe_render)
        state.plan_changed.connect(self.on_shown)
        state.calibration_changed.connect(self.on_shown)
        self.material.textChanged.connect(lambda _text: self.on_shown())  # Source names it
        self._buttons("idle")
        self.on_shown()

    # -- state ----------------------------------------------------------------------------
    def on_shown(self) -> None:
        if self.running:
            return
        plan = self.state.plan
        if plan is None:
            self.source_label.setText("—")
            self.set_header("Choose a plan on the <b>Plan</b> page first.")
            self.start_button.setEnabled(False)
            return
        self.form.setRowVisible(self.material, self._simulated())
        src = scan_source(plan, rig=self._rig(), material=self._material())
        folder = self.session_dir.text().strip()
        if not folder or _finished_session(Path(folder)):
            # A finished session would only skip every angle: offer a fresh folder.
            self.session_dir.setText(str(default_session_folder(plan.name)))
        cal = self.state.calibration
        note = (
            f"; the accepted calibration of rig {cal.rig or '(this rig)'}"
            if cal is not None
            else "; no calibration accepted: the scan calibrates first"
        )
        self.source_label.setText(src.label + note)
        self.start_button.setEnabled(True)
        if self.values is None:
            self.set_header(f"Plan <b>{plan.name}</b>: press <b>Start</b> to scan.")

    @property
    def running(self) -> bool:
        return self.worker is not None and not self.worker.done

    def _buttons(self, mode: str) -> None:
        self.start_button.setEnabled(mode == "idle" and self.state.plan is not None)
        self.pause_button.setEnabled(mode == "running")
        self.resume_button.setEnabled(mode == "paused")
        self.abort_button.setEnabled(mode in ("running", "paused"))

    # -- commands -------------------------------------------------------------------------
    def start(self) -> None:
        plan = self.state.plan
        if plan is None or self.running:
            return
        folder = self.session_dir.text().strip()
        src = scan_source(
            plan,
            rig=self._rig(),
            material=self._material(),
            session=Path(folder) if folder else None,
            plans_folder=self.state.plan_folder,
            clock=self.state.clock,
            calibration=self.state.calibration,
        )
        self.start_source(src)

    def resume_session(self, folder: Path, **kw: Any) -> Worker | None:
        """Go on with an unfinished session (its plan, material and angles); ``kw`` to the
        source (tests pass a fake clock)."""
        plan = self.state.plan
        if plan is None or self.running:
            return None
        self.session_dir.setText(str(folder))
        src = scan_source(plan, rig=self._rig(), material=None, session=folder, resume=True, **kw)
        return self.start_source(src)

    def _simulated(self) -> bool:
        """Whether the rig to scan on is a simulated one (its camera renders a material)."""
        rig = self._rig()
        return rig.simulated if isinstance(rig, RigLink) else is_simulated(rig)

    def _material(self) -> str | None:
        """The simulated camera's sample; None for a real camera (it photographs what is there)."""
        if not self._simulated():
            return None
        return self.material.text().strip() or DEFAULT_MATERIAL

    def _rig(self) -> Any:
        """The connected rig, else what to connect for the scan (``sim`` or a rig file)."""
        return self.state.rig if self.state.rig is not None else self.state.rig_source

    def start_source(self, src: ScanSource) -> Worker:
        """Run ``src`` (the page's own or a test's); the table starts empty."""
        self.scan_source = src
        self.measured = None
        self.values = np.full((3, *src.plan.grid.shape), np.nan)
        self.filled = 0
        self._dirty = True
        self._started = time.monotonic()
        self._paused_total, self._paused_at = 0.0, None
        self.progress.setRange(0, 0)
        self.frame.set_image(None)
        self.frames = 0
        self.log.clear()
        self._log(src.label)
        stops = [self.state.rig.stop_all] if self.state.rig is not None else []
        if hasattr(src, "stop"):  # a rig the source connected itself
            stops.append(src.stop)
        self.worker = self.pool.start(
            src.events,
            name="scan",
            motion=True,
            on_abort=stops,
            on_yielded=self._event,
            on_errored=self._failed,
            on_finished=self._finished,
        )
        self.preview_timer.start()
        self._buttons("running")
        self.set_header(f"Scanning plan <b>{src.plan.name}</b>…", "busy")
        return self.worker

    def own_rig_stop(self) -> Any:
        """The running scan's ``stop`` when the scan connected a rig of its own (not the
        Rig page's), for the emergency stop; else None."""
        src = self.scan_source
        if not self.running or src is None or not hasattr(src, "stop"):
            return None
        rig = getattr(src, "rig", None)
        if rig is not None and rig is self.state.rig:
            return None  # the window's rig: the emergency stop stops it already
        return src.stop

    def pause(self) -> None:
        if self.running and not self.worker.paused:
            self.worker.pause()
            self._paused_at = time.monotonic()
            self._buttons("paused")
            self._log("paused (after the current step)")
            self.set_header("Paused. <b>Resume</b> goes on from the next arm angle.", "busy")

    def resume(self) -> None:
        if self.running and self.worker.paused:
            if self._paused_at is not None:
                self._paused_total += time.monotonic() - self._paused_at
                self._paused_at = None
            self.worker.resume()
            self._buttons("running")
            self._log("resumed")
            self.set_header("Scanning…", "busy")

    def abort(self) -> None:
        if self.running:
            self._log("abort requested")
            self.worker.abort()

    # -- events (GUI thread) --------------------------------------------------------------
    def _log(self, text: str) -> None:
        self.log.appendPlainText(f"{time.strftime('%H:%M:%S')}  {text}")

    def _event(self, ev: ScanEvent) -> None:
        if ev.message and ev.kind != "binned":
            self._log(ev.message)
        if ev.total:
            self.progress.setRange(0, ev.total)
            self.progress.setValue(ev.done)
            self.eta.setText(format_eta(self._eta(ev.done, ev.total)))
        if ev.kind == "binned" and ev.bins is not None and self.values is not None:
            flat = self.values.reshape(3, -1)  # a view: writes land in self.values
            flat[:, ev.bins] = ev.values
            # A real scan sends a bin again whenever its running mean changes: count bins.
            self.filled = int(np.count_nonzero(np.any(np.isfinite(flat), axis=0)))
            self._dirty = True
            self._log(f"{ev.message}  ({self.filled:,} bins filled)")
        if ev.kind == "binned" and "hdr_rgb8" in ev.extra:
            self.frame.set_image(ev.extra["hdr_rgb8"])
            name = Path(ev.extra["hdr_path"]).name
            self.frame.title.setText(f"<b>HDR {name}, arm {ev.arm_angle:.1f}°</b>")
            self.frames += 1
        if ev.kind == "finished" and "measured" in ev.extra:
            # The session's trimmed means (the paper's final values), not the running means.
            self.measured = ev.extra["measured"]
            self.state.set_session(Path(ev.extra["session"]), ev.extra.get("info", {}))

    def _eta(self, done: int, total: int) -> float | None:
        if done <= 0:
            return None
        active = time.monotonic() - self._started - self._paused_total
        return active / done * (total - done)

    def _failed(self, err: BaseException) -> None:
        self._log(f"ERROR: {err}")
        self.error(err, "scan")
        folder = self._kept_session()
        if folder is None:
            self.set_header(f"The scan stopped on an error: {err}", "error")
            return
        # The session on disk keeps every finished arm angle: say how to go on.
        self.state.set_session(folder, {})
        self.set_header(
            f"The scan stopped on an error: {err}<br>The session {folder.name} keeps what was "
            "measured: check the device (Rig page), then press <b>Start</b> to resume from the "
            "next arm angle, or reopen it later with File → Open Session.",
            "error",
        )

    def _kept_session(self) -> Path | None:
        """The session folder the current real scan records into, once it exists."""
        src = self.scan_source
        folder = src.session if src is not None else None
        if folder is None or not (Path(folder) / "session.json").is_file():
            return None
        return Path(folder)

    def _finished(self) -> None:
        worker = self.worker
        self.preview_timer.stop()
        self._buttons("idle")
        self._dirty = True
        self._maybe_render()
        aborted = worker is not None and worker.aborted
        if self.measured is not None:
            self.state.set_measured(self.measured)
        elif self.values is not None and self.filled:
            self.state.set_measured(TabulatedBrdf(self.values.copy(), name="scan"))
        if aborted:
            self._log("scan aborted")
            kept = self._kept_session()
            if kept is not None:
                self.state.set_session(kept, {})
            again = "Start resumes the session" if kept is not None else "Start again"
            self.set_header(
                f"Scan aborted with {self.filled:,} bins filled. {again}, or reconstruct "
                "from what was measured.",
                "error",
            )
        elif self.header_state != "error":
            self.progress.setValue(self.progress.maximum())
            self.eta.setText("done")
            self.set_header(
                f"Scan finished: {self.filled:,} bins measured. Go on to <b>Reconstruct</b>.",
                "done",
            )

    # -- preview --------------------------------------------------------------------------
    def _maybe_render(self) -> None:
        if not self._dirty or self.values is None or self.pool.busy("scan-preview"):
            return
        self._dirty = False
        self.pool.start(
            render_preview,
            self.values.copy(),  # the worker gets a snapshot; the scan keeps filling ours
            name="scan-preview",
            on_returned=self._show_preview,
            on_errored=lambda err: self.error(err, "preview"),
        )

    def _show_preview(self, images: tuple[np.ndarray, np.ndarray]) -> None:
        slice_img, sphere_img = images
        self.slice.set_image(slice_img)
        self.sphere.set_image(sphere_img)
        self.previews += 1
        if self._dirty and not self.preview_timer.isActive():
            self._maybe_render()  # the last bins arrived while this one rendered

    def shutdown(self) -> None:
        self.preview_timer.stop()

    def status(self) -> dict[str, Any]:
        return {
            "running": self.running,
            "filled": self.filled,
            "previews": self.previews,
            "frames": self.frames,
        }
