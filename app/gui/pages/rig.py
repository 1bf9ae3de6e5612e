"""Rig: choose the rig, connect, watch each axis, jog / home / move / stop it."""

from __future__ import annotations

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
    QWidget,
)

from ...rig_link import RigLink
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
        self.status.setMinimumWidth(380)
        self.step = QDoubleSpinBox(decimals=2, minimum=0.01, maximum=360.0, value=10.0)
        self.step.setToolTip("jog step")
        self.minus, self.plus = QPushButton("− Jog"), QPushButton("Jog +")
        self.home = QPushButton("Home")
        self.target = QDoubleSpinBox(decimals=2, minimum=-1e6, maximum=1e6)
        self.move = QPushButton("Move to")
        self.stop = QPushButton("Stop")
        self.stop.setStyleSheet("QPushButton { color: #fff; background: #a33; font-weight: bold }")
        self.minus.clicked.connect(lambda: self.jog(-1))
        self.plus.clicked.connect(lambda: self.jog(+1))
        self.home.clicked.connect(self.do_home)
        self.move.clicked.connect(lambda: self.move_to(self.target.value()))
        self.stop.clicked.connect(self.do_stop)
        grid = QGridLayout(self)
        grid.addWidget(self.status, 0, 0, 1, 7)
        for col, w in enumerate(
            (QLabel("step"), self.step, self.minus, self.plus, self.home, self.stop)
        ):
            grid.addWidget(w, 1, col)
        grid.addWidget(QLabel("target"), 2, 0)
        grid.addWidget(self.target, 2, 1)
        grid.addWidget(self.move, 2, 2)
        self.last: dict[str, Any] = {}
        self.set_enabled(False)

    @property
    def axis(self) -> Any:
        rig = self.page.state.rig
        return rig.axes.get(self.role) if rig else None

    def set_enabled(self, on: bool) -> None:
        for w in (self.minus, self.plus, self.home, self.move, self.stop, self.step, self.target):
            w.setEnabled(on)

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
        self.body.addWidget(self.description)
        self.panels = {role: AxisPanel(self, role) for role in ("turntable", "stage")}
        for panel in self.panels.values():
            self.body.addWidget(panel)
        self.camera = QLabel("Camera: not connected")
        self.body.addWidget(self.camera)
        self.config_view = QPlainTextEdit()
        self.config_view.setReadOnly(True)
        self.config_view.setPlaceholderText("the rig file appears here once loaded")
        self.body.addWidget(QLabel("Rig file (read-only; edit the .toml and reconnect):"))
        self.body.addWidget(self.config_view, 1)
        self.thread_error.connect(self._thread_error)
        #: The rig being connected: set until the connect worker's answer reaches the page.
        self.pending: RigLink | None = None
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
        link = RigLink(self.source(), clock=self.state.clock)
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
        self._show_file(link)
        self.disconnect_button.setEnabled(True)
        self.timer.start()
        sim = " (simulators running in this program)" if link.simulated else ""
        self.set_header(
            f"Connected to <b>{cfg.name}</b>{sim}. Jog or home the axes to check them, then go "
            "on to <b>Calibrate</b> or <b>Plan</b>. The red EMERGENCY STOP stops every axis.",
            "done",
        )
        self.message(f"connected to rig {cfg.name}")

    def _show_file(self, link: RigLink) -> None:
        try:
            from devices.config import builtin_rig

            path = builtin_rig("sim") if link.simulated else Path(link.source)
            self.config_view.setPlainText(path.read_text(encoding="utf-8"))
        except Exception as err:  # showing the file is a courtesy; the rig is connected
            self.config_view.setPlainText(f"(cannot show the rig file: {err})")

    def _connect_failed(self, err: BaseException, link: RigLink) -> None:
        self.pending = None
        self.connect_button.setEnabled(True)
        self.set_header(
            f"Could not connect to <b>{link.source}</b>: {err}<br>Check the rig file and "
            "that the devices are powered and cabled, then Connect again.",
            "error",
        )
        self.error(err, "connect")

    def disconnect_rig(self) -> None:
        link = self.state.rig
        if link is None:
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
        self.set_header("Disconnected. Choose a rig and press <b>Connect</b>.")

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
