"""Rig: choose the rig, view and edit its file, connect, watch each axis, jog / home / stop it,
reset a drive alarm."""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

from PySide6.QtCore import QTimer, Signal, Slot
from PySide6.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QPlainTextEdit,
    QPushButton,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from devices.config import RigConfig

from ...rig_link import RigLink, reset_alarm
from .. import rig_editor
from ..state import AppState
from ..workers import WorkerPool
from .base import Page

#: How often the axes are read while connected (ms). A read is one short request per axis.
POLL_MS = 250
SIM = "sim (simulated rig, in-process simulators)"


def status_text(role: str, st: dict[str, Any]) -> str:
    """One line for an axis reading: position, and the flags an operator looks for."""
    if "error" in st:
        return f"{role}: no reading ({st['error']})"
    flags = ["moving" if st["moving"] else "idle"]
    flags.append("homed" if st["homed"] else "not homed")
    if st["in_position"]:
        flags.append("in position")
    if st["alarm"]:
        flags.append(f"ALARM {st['alarm_code']}")
    return f"{role}: {st['position']:.2f} {st['units']}  —  {', '.join(flags)}"


class AxisPanel(QGroupBox):
    """Status and commands of one axis; commands run in workers, Stop on a bare thread."""

    def __init__(self, page: RigPage, role: str) -> None:
        super().__init__(role.capitalize())
        self.page, self.role = page, role
        self.status = QLabel(f"{role}: not connected")
        self.status.setMinimumWidth(300)
        self.step = QDoubleSpinBox(decimals=2, minimum=0.01, maximum=360.0, value=10.0)
        self.step.setToolTip("jog step")
        self.minus, self.plus = QPushButton("− Jog"), QPushButton("Jog +")
        self.home = QPushButton("Home")
        self.target = QDoubleSpinBox(decimals=2, minimum=-1e6, maximum=1e6)
        self.move = QPushButton("Move to")
        self.stop = QPushButton("Stop")
        self.stop.setStyleSheet("QPushButton { color: #fff; background: #a33; font-weight: bold }")
        self.reset = QPushButton("Reset alarm")
        self.reset.setToolTip("send the drive's alarm-reset command (clear the cause first)")
        self.minus.clicked.connect(lambda: self.jog(-1))
        self.plus.clicked.connect(lambda: self.jog(+1))
        self.home.clicked.connect(self.do_home)
        self.move.clicked.connect(lambda: self.move_to(self.target.value()))
        self.stop.clicked.connect(self.do_stop)
        self.reset.clicked.connect(self.do_reset)
        grid = QGridLayout(self)
        grid.addWidget(self.status, 0, 0, 1, 7)
        for col, w in enumerate(
            (QLabel("step"), self.step, self.minus, self.plus, self.home, self.stop)
        ):
            grid.addWidget(w, 1, col)
        grid.addWidget(QLabel("target"), 2, 0)
        grid.addWidget(self.target, 2, 1)
        grid.addWidget(self.move, 2, 2)
        grid.addWidget(self.reset, 2, 4)
        self.last: dict[str, Any] = {}
        self.set_enabled(False)

    @property
    def axis(self) -> Any:
        rig = self.page.state.rig
        return rig.axes.get(self.role) if rig else None

    def set_enabled(self, on: bool) -> None:
        for w in (self.minus, self.plus, self.home, self.move, self.stop, self.step, self.target):
            w.setEnabled(on)
        self.reset.setEnabled(on and hasattr(self.axis, "reset_alarm"))

    def configure(self, axis: Any) -> None:
        units = axis.units
        self.step.setSuffix(f" {units}")
        self.target.setSuffix(f" {units}")
        self.target.setRange(axis.limits.low, axis.limits.high)
        self.target.setToolTip(f"soft limits [{axis.limits.low:g}, {axis.limits.high:g}] {units}")
        self.set_enabled(True)

    def show_status(self, st: dict[str, Any] | None) -> None:
        if st is None:
            self.status.setText(f"{self.role}: not connected")
            return
        self.last = st
        self.status.setText(status_text(self.role, st))
        colour = "#f77" if st.get("alarm") or "error" in st else ("#fc6" if st["moving"] else "")
        self.status.setStyleSheet(f"color: {colour}" if colour else "")

    # -- commands ---------------------------------------------------------------------------
    def jog(self, sign: int) -> None:
        axis = self.axis
        if axis is None:
            return
        base = self.last.get("position")
        if base is None:
            self.page.error("no position read yet; wait for the status", self.role)
            return
        self.move_to(base + sign * self.step.value())

    def move_to(self, target: float) -> None:
        axis = self.axis
        if axis is None:
            return
        self.page.run_motion(f"move-{self.role}", axis, axis.move_to, target)

    def do_home(self) -> None:
        axis = self.axis
        if axis is not None:
            self.page.run_motion(f"home-{self.role}", axis, axis.home)

    def do_reset(self) -> None:
        """Reset a drive alarm in a worker; the answer comes back as a message."""
        axis, name = self.axis, f"reset-{self.role}"
        if axis is None:
            return
        if self.page.pool.busy(name):
            self.page.message(f"{name}: already running", "warning")
            return
        self.page.pool.start(
            reset_alarm,
            axis,
            self.role,
            name=name,
            on_returned=self._was_reset,
            on_errored=lambda err: self.page.error(err, name),
        )

    def _was_reset(self, result: tuple[Any, Any]) -> None:
        _st, cleared = result
        what = "no alarm was set" if cleared is None else f"alarm {cleared} reset"
        self.page.message(f"{self.role}: {what}")

    def do_stop(self) -> None:
        axis = self.axis
        if axis is None:
            return
        # A bare thread: a stop must not queue behind the move it is stopping.
        self.page.pool.start_thread(
            lambda: self.page.safe(axis.stop, self.role), f"stop-{self.role}"
        )


class RigPage(Page):
    title = "1 · Rig"
    #: From bare threads (stops): queued to the GUI thread, since the page lives there.
    thread_error = Signal(str)

    def __init__(self, state: AppState, pool: WorkerPool, parent: QWidget | None = None) -> None:
        super().__init__(state, pool, parent)
        self.choice = QComboBox()
        self.choice.addItem(SIM, "sim")
        if state.rig_source != "sim":
            self.choice.addItem(state.rig_source, state.rig_source)
            self.choice.setCurrentIndex(1)
        browse = QPushButton("Rig file…")
        browse.clicked.connect(self.browse)
        self.connect_button = QPushButton("Connect")
        self.connect_button.clicked.connect(self.connect_rig)
        self.disconnect_button = QPushButton("Disconnect")
        self.disconnect_button.clicked.connect(self.disconnect_rig)
        self.disconnect_button.setEnabled(False)
        row = QHBoxLayout()
        row.addWidget(QLabel("Rig:"))
        row.addWidget(self.choice, 1)
        row.addWidget(browse)
        row.addWidget(self.connect_button)
        row.addWidget(self.disconnect_button)
        self.body.addLayout(row)
        self.description = QLabel("")
        self.description.setWordWrap(True)
        self.panels = {role: AxisPanel(self, role) for role in ("turntable", "stage")}
        self.camera = QLabel("Camera: not connected")
        devices = QWidget()
        lay = QVBoxLayout(devices)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.description)
        for panel in self.panels.values():
            lay.addWidget(panel)
        lay.addWidget(self.camera)
        lay.addStretch(1)
        split = QSplitter()
        split.addWidget(devices)
        split.addWidget(self._build_editor())
        split.setSizes([560, 500])
        self.body.addWidget(split, 1)
        self.thread_error.connect(self._thread_error)
        #: The rig being connected: set until the connect worker's answer reaches the page.
        self.pending: RigLink | None = None
        #: The edited rig that Apply validated: Connect uses it until another rig is chosen.
        self.applied: RigConfig | None = None
        self._reconnect = False
        self.choice.currentIndexChanged.connect(self._choice_changed)
        self.load_text()
        self.timer = QTimer(self)
        self.timer.setInterval(POLL_MS)
        self.timer.timeout.connect(self.poll)
        self.set_header(
            "Choose the rig (the simulated rig needs no hardware) and press <b>Connect</b>."
        )

    # -- choosing and connecting ------------------------------------------------------------
    def source(self) -> str:
        return str(self.choice.currentData())

    def browse(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Rig file", "", "Rig files (*.toml)")
        if path:
            self.choose(path)

    def choose(self, source: str) -> None:
        """Select a rig: ``"sim"`` or a .toml path (adds it to the list)."""
        i = self.choice.findData(source)
        if i < 0:
            self.choice.addItem(source, source)
            i = self.choice.count() - 1
        self.choice.setCurrentIndex(i)

    def connect_rig(self) -> None:
        if self.state.rig is not None or self.pool.busy("connect"):
            return
        link = RigLink(self.source(), config=self.applied, clock=self.state.clock)
        self.pending = link
        self.connect_button.setEnabled(False)
        self.set_header(f"Connecting to <b>{link.source}</b>…", "busy")
        self.pool.start(
            link.connect,
            name="connect",
            on_returned=self._connected,
            on_errored=lambda err, link=link: self._connect_failed(err, link),
        )

    def _connected(self, link: RigLink) -> None:
        if self.pending is not link:
            return  # the window closed (and closed this link) before the answer came
        self.pending = None
        self.state.set_rig(link)
        cfg = link.config
        assert cfg is not None
        self.description.setText(f"<b>{cfg.name}</b>: {cfg.description}")
        for role, panel in self.panels.items():
            axis = link.axes.get(role)
            panel.setVisible(axis is not None)
            if axis is not None:
                panel.configure(axis)
        cam = link.camera
        self.camera.setText(f"Camera: {cfg.roles['camera'].driver} driver, connected ({cam.name})")
        self.disconnect_button.setEnabled(True)
        self.timer.start()
        sim = " (simulators running in this program)" if link.simulated else ""
        if self.applied is not None:
            sim += " with the edited rig file"
        self.set_header(
            f"Connected to <b>{cfg.name}</b>{sim}. Jog or home the axes to check them, then go "
            "on to <b>Calibrate</b> or <b>Plan</b>. The red EMERGENCY STOP stops every axis.",
            "done",
        )
        self.message(f"connected to rig {cfg.name}")

    def _connect_failed(self, err: BaseException, link: RigLink) -> None:
        self.pending = None
        self.connect_button.setEnabled(True)
        self.set_header(
            f"Could not connect to <b>{link.source}</b>: {err}<br>Check the rig file and "
            "that the devices are powered and cabled, then Connect again.",
            "error",
        )
        self.error(err, "connect")

    def _in_use(self) -> str | None:
        """The job using the rig (a scan, a calibration), if one runs: it must end first."""
        for name in ("scan", "calibrate"):
            if self.pool.busy(name):
                return name
        return None

    def disconnect_rig(self) -> None:
        link = self.state.rig
        if link is None:
            return
        busy = self._in_use()
        if busy is not None:
            self.message(f"the {busy} uses the rig: abort it (or let it end) first", "warning")
            self._reconnect = False
            return
        self.timer.stop()
        self.state.set_rig(None)
        self.disconnect_button.setEnabled(False)
        for panel in self.panels.values():
            panel.set_enabled(False)
            panel.show_status(None)
        self.camera.setText("Camera: not connected")
        self.pool.start(link.close, name="disconnect", on_finished=self._disconnected)

    def _disconnected(self) -> None:
        self.connect_button.setEnabled(True)
        if self._reconnect:  # Apply: connect again with the edited rig
            self._reconnect = False
            self.connect_rig()
            return
        self.set_header("Disconnected. Choose a rig and press <b>Connect</b>.")

    # -- the rig file: view, edit, validate, save as, apply ---------------------------------
    def _build_editor(self) -> QWidget:
        self.editor = QPlainTextEdit()
        self.editor.setPlaceholderText("the rig file's TOML")
        self.editor.setLineWrapMode(QPlainTextEdit.LineWrapMode.NoWrap)
        font = self.editor.font()
        font.setFamily("monospace")
        self.editor.setFont(font)
        self._validations = 0
        self._loaded_text = ""  # the file's text as read: edited means "differs from it"
        self.editor.textChanged.connect(
            lambda: self._modified(self.editor.toPlainText() != self._loaded_text)
        )
        self.file_label = QLabel("Rig file:")
        self.file_label.setWordWrap(True)  # a long path must not widen the window
        self.revert_button = QPushButton("Revert")
        self.revert_button.setToolTip("reload the rig file, dropping the edits")
        self.validate_button = QPushButton("Validate")
        self.save_button = QPushButton("Save as…")
        self.save_button.setToolTip("a shipped rig is never overwritten: save edits to a new file")
        self.apply_button = QPushButton("Apply")
        self.apply_button.setToolTip("validate the text and (re)connect the rig with it")
        self.revert_button.clicked.connect(self.load_text)
        self.validate_button.clicked.connect(self.validate)
        self.save_button.clicked.connect(self._ask_save)
        self.apply_button.clicked.connect(self.apply)
        self.validation = QLabel("")
        self.validation.setWordWrap(True)
        bar = QHBoxLayout()
        bar.addWidget(self.file_label, 1)
        for b in (self.revert_button, self.validate_button, self.save_button, self.apply_button):
            bar.addWidget(b)
        box = QGroupBox("Rig file")
        lay = QVBoxLayout(box)
        lay.addLayout(bar)
        lay.addWidget(self.editor, 1)
        lay.addWidget(self.validation)
        return box

    def editing_name(self) -> str:
        """The file name the editor's text belongs to (what errors name)."""
        try:
            return rig_editor.rig_file(self.source()).name
        except Exception:  # a missing shipped rig: still a name to show
            return "rig.toml"

    def load_text(self) -> None:
        """Show the chosen rig's file in the editor (a small local file: read here)."""
        source = self.source()
        try:
            text = rig_editor.read_text(source)
        except Exception as err:  # shown, not raised: the operator can still type a rig
            text = ""
            self._show_invalid(err)
        else:
            self.validation.setText("")
        self._loaded_text = text
        self.editor.setPlainText(text)
        self._modified(False)

    def _modified(self, modified: bool) -> None:
        try:
            path = rig_editor.rig_file(self.source())
        except Exception:  # no such shipped rig: the choice is what there is to show
            path = self.source()
        shipped = rig_editor.is_shipped(path)
        shipped = " (shipped with brdflab: Save as… keeps edits)" if shipped else ""
        mark = "  — edited, not saved" if modified else ""
        self.file_label.setText(f"<b>{path}</b>{shipped}{mark}")
        self.revert_button.setEnabled(modified)

    def _choice_changed(self, _index: int) -> None:
        self.applied = None
        self.state.rig_source = self.source()
        self.load_text()

    def validate(self) -> None:
        """Check the editor's text as a rig file (in a worker); the answer shows below it."""
        self._run_validation(on_valid=self._show_valid)

    def _run_validation(self, *, on_valid: Any) -> None:
        # Every press validates the text as it is now; an older answer still on its way is
        # dropped (the token), so the label always speaks of the latest text.
        self._validations += 1
        token = self._validations

        def current(fn: Any) -> Any:
            return lambda result: fn(result) if token == self._validations else None

        self.validation.setText("validating…")
        self.validation.setStyleSheet("")
        self.pool.start(
            partial(rig_editor.validate_text, self.editor.toPlainText(), name=self.editing_name()),
            name="rig-validate",
            on_returned=current(on_valid),
            on_errored=current(self._show_invalid),
        )

    def _show_valid(self, cfg: RigConfig) -> None:
        roles = ", ".join(f"{r} {rc.driver}" for r, rc in cfg.roles.items())
        self.validation.setText(f"✓ valid: rig <b>{cfg.name}</b> — {roles}")
        self.validation.setStyleSheet("color: #6c6")

    def _show_invalid(self, err: BaseException) -> None:
        self.validation.setText(f"✗ {err}")
        self.validation.setStyleSheet("color: #f77")
        self.error(err, "rig file")

    def _ask_save(self) -> None:
        start = str(rig_editor.user_rig_path(Path(self.editing_name()).stem + "-edited"))
        path, _ = QFileDialog.getSaveFileName(self, "Save rig as", start, "Rig files (*.toml)")
        if path:
            self.save_as(path)

    def save_as(self, path: str | Path) -> None:
        """Validate the text and write it to ``path`` (never a shipped rig); then choose it."""
        self.pool.start(
            rig_editor.save_text,
            self.editor.toPlainText(),
            Path(path),
            name="rig-save",
            on_returned=self._saved,
            on_errored=self._show_invalid,
        )

    def _saved(self, result: tuple[Path, RigConfig]) -> None:
        path, cfg = result
        self.choose(str(path))
        self.load_text()  # the saved text back from disk: the editor is clean again
        self._show_valid(cfg)
        self.message(f"rig file saved: {path}")

    def apply(self) -> None:
        """Validate the text, then connect with it (reconnecting a connected rig)."""
        self._run_validation(on_valid=self._apply_valid)

    def _apply_valid(self, cfg: RigConfig) -> None:
        self._show_valid(cfg)
        self.applied = cfg
        if self.pending is not None or self.pool.busy("connect"):
            self.message("a connection is under way; Apply again once it is done", "warning")
            return
        self.message(f"applying the edited rig {cfg.name}: reconnecting")
        if self.state.rig is not None:
            self._reconnect = True
            self.disconnect_rig()
        else:
            self.connect_rig()

    # -- status and motion ------------------------------------------------------------------
    def poll(self) -> None:
        link = self.state.rig
        if link is None or self.pool.busy("poll"):
            return  # a slow device: skip a tick rather than pile up reads
        self.pool.start(link.status, name="poll", on_returned=self._polled)

    def _polled(self, readings: dict[str, dict[str, Any]]) -> None:
        if self.state.rig is None:
            return
        for role, st in readings.items():
            if role in self.panels:
                self.panels[role].show_status(st)

    def run_motion(self, name: str, axis: Any, fn: Any, *args: Any) -> None:
        if self.pool.busy(name):
            self.message(f"{name}: already running", "warning")
            return
        self.pool.start(
            fn,
            *args,
            name=name,
            motion=True,
            on_abort=[axis.stop],
            on_returned=lambda st: self.message(f"{name}: done at {st.position:g} {axis.units}"),
            on_errored=lambda err: self.error(err, name),
        )

    def safe(self, fn: Any, what: str) -> None:
        """Run ``fn`` (on a bare thread); a failure reaches the page as a message."""
        try:
            fn()
        except Exception as err:  # reported, never raised into a thread nobody watches
            self.thread_error.emit(f"{what}: stop failed: {err}")

    @Slot(str)
    def _thread_error(self, text: str) -> None:
        self.error(text)

    def shutdown(self) -> None:
        self.timer.stop()
