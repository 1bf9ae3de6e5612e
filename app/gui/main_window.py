"""The main window: the step list, the pages, the emergency stop, menus and remembered state."""

from __future__ import annotations

import time
from importlib import resources
from pathlib import Path
from typing import Any

from PySide6.QtCore import QSettings, QSize, Qt, Signal, Slot
from PySide6.QtGui import QAction, QCloseEvent, QIcon, QKeySequence
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QMainWindow,
    QMessageBox,
    QPushButton,
    QSizePolicy,
    QStackedWidget,
    QToolBar,
    QWidget,
)

from core.acquisition.session import Session, measured_table

from .pages.base import Page
from .pages.calibrate import CalibratePage
from .pages.export import ExportPage
from .pages.plan import PlanPage
from .pages.reconstruct import ReconstructPage
from .pages.rig import RigPage
from .pages.scan import ScanPage
from .state import AppState
from .workers import WorkerPool

ORGANISATION = "brdflab"
APPLICATION = "brdflab"
MAX_RECENT = 8
#: How long close waits for each worker after aborting it (seconds).
JOIN_TIMEOUT_S = 10.0
_STEP_MARK = {"todo": "", "busy": "  …", "done": "  ✓", "error": "  ✗"}

ABOUT = """<h3>brdflab</h3>
<p>Measuring isotropic BRDFs in the lab with few samples, after Matusik, Pfister, Brand and
McMillan, <i>Efficient Isotropic BRDF Measurement</i> (EGSR 2003).</p>
<p><b>Data.</b> The MERL BRDF database (Matusik et al. 2003) is © Mitsubishi Electric Research
Laboratories, licensed under CC BY-SA 4.0. The Neural-BRDF fits of the MERL materials
(Sztrajman, Rainer, Ritschel and Weyrich, <i>Neural BRDF Representation and Importance
Sampling</i>, 2021) are distributed under the MIT licence.</p>
<p>Built with PySide6 (Qt for Python, LGPL) and pyqtgraph (MIT).</p>"""


def load_session(path: Path) -> dict:
    """Open a session and read its measured table (worker thread; reads only).

    Returns
    -------
    dict
        ``info`` (session.json), ``plan``, ``measured`` (None before any arm angle),
        ``done`` and ``total`` arm angles.
    """
    session = Session.open(path)
    done = len(session.finished())
    table = measured_table(session) if done else None
    return {
        "path": path,
        "info": dict(session.info),
        "plan": session.plan,
        "measured": table,
        "done": done,
        "total": len(session.angles_deg),
    }


def run_stops(stops: list[tuple[str, Any]]) -> list[str]:
    """Call every stop (any thread); the errors, one line each. A stop may return a list of
    errors (``RigLink.stop_all``) or raise; either way the others still run."""
    errors: list[str] = []
    for what, stop in stops:
        try:
            result = stop()
        except Exception as err:  # reported to the operator, never raised into the thread
            errors.append(f"{what}: {err or type(err).__name__}")
            continue
        if isinstance(result, list):
            errors.extend(str(e) for e in result)
    return errors


def icon() -> QIcon:
    path = resources.files("resources").joinpath("icons", "brdflab.svg")
    return QIcon(str(path))


class MainWindow(QMainWindow):
    """The operator's window.

    Parameters
    ----------
    rig
        ``"sim"`` or a rig file, preselected on the Rig page.
    session
        A session folder to open at start.
    settings
        Where window state and recent sessions live (tests pass their own).
    plan_folder
        Plan folder override (else ``$BRDFLAB_PLANS`` or the user data folder).
    clock
        For the rig's drivers and simulators (a FakeClock: simulated motion takes no time).
    """

    estop_done = Signal(list)  # from the emergency-stop thread: errors of failed stops

    def __init__(
        self,
        *,
        rig: str = "sim",
        session: str | Path | None = None,
        settings: QSettings | None = None,
        plan_folder: str | None = None,
        clock: object = None,
    ) -> None:
        super().__init__()
        self.setWindowTitle("brdflab — BRDF measurement")
        self.setWindowIcon(icon())
        self.settings = settings or QSettings(ORGANISATION, APPLICATION)
        self.state = AppState(rig_source=rig, plan_folder=plan_folder, clock=clock)
        self.state.settings = self.settings
        self.pool = WorkerPool(self)
        self._closed = False
        self.loaded_session: dict | None = None  # what the last open_session loaded
        self.resume_box: QMessageBox | None = None

        self.pages: dict[str, Page] = {
            "rig": RigPage(self.state, self.pool),
            "calibrate": CalibratePage(self.state, self.pool),
            "plan": PlanPage(self.state, self.pool),
            "scan": ScanPage(self.state, self.pool),
            "reconstruct": ReconstructPage(self.state, self.pool),
            "export": ExportPage(self.state, self.pool),
        }
        self.steps = QListWidget()
        self.steps.setFixedWidth(180)
        self.steps.setStyleSheet(
            "QListWidget { font-size: 14px } QListWidget::item { padding: 9px 6px }"
        )
        self.steps.setIconSize(QSize(20, 20))
        self.stack = QStackedWidget()
        for key, page in self.pages.items():
            item = QListWidgetItem(page.title)
            item.setData(Qt.ItemDataRole.UserRole, key)
            self.steps.addItem(item)
            self.stack.addWidget(page)
            page.header_changed.connect(lambda st, k=key: self._mark_step(k, st))
        self.steps.currentRowChanged.connect(self._show_row)
        central = QWidget()
        lay = QHBoxLayout(central)
        lay.addWidget(self.steps)
        lay.addWidget(self.stack, 1)
        self.setCentralWidget(central)

        self._build_toolbar()
        self._build_menus()
        self.status = QLabel("Ready")
        self.statusBar().addWidget(self.status, 1)
        self.estop_state = QLabel("")
        self.statusBar().addPermanentWidget(self.estop_state)
        self.rig_status = QLabel("rig: not connected")
        self.statusBar().addPermanentWidget(self.rig_status)
        self.state.message.connect(self._on_message)
        self.state.rig_changed.connect(self._on_rig)
        # A session the Scan page made is as recent as one opened: File → Recent finds it.
        self.state.session_changed.connect(self._session_changed)
        self.estop_done.connect(self._estop_done)

        self.steps.setCurrentRow(0)
        self._restore()
        if session is not None:
            self.open_session(Path(session))

    # -- layout ---------------------------------------------------------------------------
    def _build_toolbar(self) -> None:
        bar = QToolBar("Safety")
        bar.setObjectName("safety")
        bar.setMovable(False)
        bar.setFloatable(False)
        self.estop = QPushButton("EMERGENCY STOP")
        self.estop.setObjectName("estop")
        self.estop.setToolTip("Stop every axis now (Esc)")
        self.estop.setShortcut(QKeySequence(Qt.Key.Key_Escape))
        self.estop.setMinimumHeight(40)
        self.estop.setSizePolicy(QSizePolicy.Policy.Minimum, QSizePolicy.Policy.Fixed)
        self.estop.setStyleSheet(
            "QPushButton#estop { background: #d01010; color: white; font-weight: bold;"
            " font-size: 15px; padding: 6px 18px; border: 2px solid #700; border-radius: 6px }"
            "QPushButton#estop:pressed { background: #900 }"
        )
        self.estop.clicked.connect(self.emergency_stop)
        bar.addWidget(self.estop)
        self.addToolBar(Qt.ToolBarArea.TopToolBarArea, bar)

    def _build_menus(self) -> None:
        file = self.menuBar().addMenu("&File")
        open_action = QAction("&Open Session…", self)
        open_action.setShortcut(QKeySequence.StandardKey.Open)
        open_action.triggered.connect(self._ask_session)
        file.addAction(open_action)
        self.recent_menu = file.addMenu("&Recent Sessions")
        file.addSeparator()
        quit_action = QAction("&Quit", self)
        quit_action.setShortcut(QKeySequence.StandardKey.Quit)
        quit_action.triggered.connect(self.close)
        file.addAction(quit_action)
        help_menu = self.menuBar().addMenu("&Help")
        about = QAction("&About brdflab", self)
        about.triggered.connect(self.show_about)
        help_menu.addAction(about)
        self._fill_recent()

    def _show_row(self, row: int) -> None:
        if row < 0:
            return
        self.stack.setCurrentIndex(row)
        page = self.stack.widget(row)
        if isinstance(page, Page):
            page.on_shown()

    def show_page(self, key: str) -> Page:
        self.steps.setCurrentRow(list(self.pages).index(key))
        return self.pages[key]

    def _mark_step(self, key: str, state: str) -> None:
        row = list(self.pages).index(key)
        self.steps.item(row).setText(self.pages[key].title + _STEP_MARK.get(state, ""))

    @Slot(str, str)
    def _on_message(self, level: str, text: str) -> None:
        self.status.setText(text)
        self.status.setStyleSheet("color: #f55" if level == "error" else "")

    def _on_rig(self) -> None:
        rig = self.state.rig
        name = rig.config.name if rig and rig.config else None
        self.rig_status.setText(f"rig: {name} connected" if name else "rig: not connected")

    # -- safety ---------------------------------------------------------------------------
    def emergency_stop(self) -> None:
        """Stop every connected axis now, whatever else runs.

        The stops run on a fresh thread, never in the worker queue (a busy move or scan
        worker cannot delay them) and never on the GUI thread (a silent device may take a
        reply timeout). Workers that move devices are flagged so they do not go on. A scan
        that connected a rig of its own (none on the Rig page) has that rig stopped too.
        """
        self.pool.abort_motion()
        stops: list[tuple[str, Any]] = []
        rig = self.state.rig
        if rig is not None:
            stops.append(("rig", rig.stop_all))
        scan = self.pages["scan"]
        scan_stop = scan.own_rig_stop() if isinstance(scan, ScanPage) else None
        if scan_stop is not None:
            stops.append(("scan rig", scan_stop))
        if not stops:
            self.state.say("EMERGENCY STOP: no rig connected", "warning")
            return
        self.state.say("EMERGENCY STOP: stopping every axis…", "error")
        self.pool.start_thread(lambda: self.estop_done.emit(run_stops(stops)), "estop")

    @Slot(list)
    def _estop_done(self, errors: list) -> None:
        # Kept in a permanent label: later messages must not hide that a stop happened.
        stamp = time.strftime("%H:%M:%S")
        if errors:
            text = f"EMERGENCY STOP {stamp}: some stops FAILED: " + "; ".join(errors)
        else:
            text = f"EMERGENCY STOP {stamp}: every axis was told to stop"
        self.estop_state.setText(text)
        self.estop_state.setStyleSheet("color: #e22; font-weight: bold")
        self.state.say(text, "error")

    # -- sessions -------------------------------------------------------------------------
    def _ask_session(self) -> None:
        start = str(self.state.session or Path.home())
        path = QFileDialog.getExistingDirectory(self, "Open session folder", start)
        if path:
            self.open_session(Path(path))

    def open_session(self, path: Path) -> bool:
        """Make ``path`` the current session and load it in a worker; remember it as recent.

        When loaded (:func:`load_session`) the session's plan and measured table go to the
        Plan, Scan and Reconstruct pages; an unfinished session is offered for resuming.
        Returns False when ``path`` is not a folder (an unreadable one is reported when the
        worker fails).
        """
        path = Path(path)
        if not path.is_dir():
            self.state.say(f"{path}: no such session folder", "error")
            return False
        self.state.set_session(path, {})  # remembered as recent (_session_changed)
        self.state.say(f"opening session {path}…")
        self.pool.start(
            load_session,
            path,
            name="open-session",
            on_returned=self._session_loaded,
            on_errored=lambda err: self.state.say(f"cannot open session: {err}", "error"),
        )
        return True

    def _session_loaded(self, loaded: dict) -> None:
        path, info = loaded["path"], loaded["info"]
        self.state.set_session(path, info)
        self.state.set_plan(loaded["plan"])
        if loaded["measured"] is not None:
            self.state.set_measured(loaded["measured"])
        state, done, total = info.get("state"), loaded["done"], loaded["total"]
        self.state.say(f"session {path}: {state}, {done} of {total} arm angles measured")
        self.loaded_session = loaded
        if state == "finished" and done >= total:
            self.show_page("reconstruct")
            return
        box = QMessageBox(self)
        box.setWindowTitle("Unfinished session")
        box.setText(
            f"{path.name} is {state}: {done} of {total} arm angles measured. Resume the scan?"
        )
        resume = box.addButton("Resume scan", QMessageBox.ButtonRole.AcceptRole)
        box.addButton("Not now", QMessageBox.ButtonRole.RejectRole)
        resume.clicked.connect(lambda: self.resume_session())
        box.open()  # not exec(): nothing waits on the operator's answer
        self.resume_box = box

    def resume_session(self, **kw) -> object:
        """Go on scanning the current (unfinished) session on the Scan page."""
        if self.state.session is None:
            return None
        page = self.show_page("scan")
        return page.resume_session(self.state.session, **kw)

    def _session_changed(self) -> None:
        path = self.state.session
        if path is not None:
            self.remember_session(Path(path))

    def remember_session(self, path: Path) -> None:
        """Put ``path`` first in File → Recent Sessions (kept in the settings)."""
        current = self._recent()
        if current[:1] != [str(path)]:  # set_session fires often for the same folder
            recent = [p for p in current if p != str(path)]
            self.settings.setValue("recentSessions", [str(path), *recent][:MAX_RECENT])
            self.settings.setValue("lastSession", str(path))
            self.settings.sync()  # a crash must not lose the session it just made
            self._fill_recent()
        self.setWindowTitle(f"brdflab — {path.name}")

    def _recent(self) -> list[str]:
        value = self.settings.value("recentSessions", [])
        if isinstance(value, str):  # QSettings hands back a lone string for a 1-item list
            value = [value]
        return [str(v) for v in (value or [])]

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        recent = self._recent()
        for p in recent:
            act = self.recent_menu.addAction(p)
            act.triggered.connect(lambda _=False, p=p: self.open_session(Path(p)))
        self.recent_menu.setEnabled(bool(recent))

    # -- about ----------------------------------------------------------------------------
    def show_about(self) -> QMessageBox:
        box = QMessageBox(self)
        box.setWindowTitle("About brdflab")
        box.setIconPixmap(self.windowIcon().pixmap(64, 64))
        box.setTextFormat(Qt.TextFormat.RichText)
        box.setText(ABOUT)
        box.open()  # not exec(): the window (and the scan) keep running behind it
        return box

    # -- state across runs ----------------------------------------------------------------
    def _restore(self) -> None:
        geometry = self.settings.value("geometry")
        if geometry is not None:
            self.restoreGeometry(geometry)
        else:
            self.resize(1280, 820)
        state = self.settings.value("windowState")
        if state is not None:
            self.restoreState(state)

    def closeEvent(self, event: QCloseEvent) -> None:
        """Save state, then stop timers, abort and join every worker, close the rig."""
        if not self._closed:
            self._closed = True
            self.settings.setValue("geometry", self.saveGeometry())
            self.settings.setValue("windowState", self.saveState())
            self.settings.sync()
            for page in self.pages.values():
                page.shutdown()
            stuck = self.pool.join_all(JOIN_TIMEOUT_S)
            rig = self.state.rig
            if rig is not None:
                self.state.rig = None
                rig.close()  # stops the axes and the in-process simulators
            rig_page = self.pages["rig"]
            pending = rig_page.pending if isinstance(rig_page, RigPage) else None
            if pending is not None and pending is not rig:
                # Connected after the window began closing: its answer never arrived.
                rig_page.pending = None
                pending.close()
            stuck += self.pool.join_all(JOIN_TIMEOUT_S)
            if stuck:
                print(f"brdflab: workers still running at exit: {', '.join(stuck)}")
        super().closeEvent(event)
