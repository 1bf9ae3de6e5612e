"""The GUI demonstrating itself: a whole simulated session, driven through the widgets.

``brdflab gui --rig sim --demo --screenshots DIR --session DIR`` runs :func:`run_demo`: it
opens the real window, then does what an operator does, page by page — picks the simulated
rig, validates its rig file and presses Connect, homes the turntable; runs the calibration,
looks at a highlight view and accepts it; picks a plan and waits for its arm angles; types
the session folder and presses Start; picks a method and presses Reconstruct; presses Export
all into the session (MERL file, EXR slices, previews, report) — by clicking the buttons and
setting the lists and fields the operator uses, and waiting for the workers' signals in a
local event loop. A screenshot of the window is taken on every page, and the exported MERL
file is read back.

The simulated rig runs on a :class:`devices.clock.FakeClock` (as ``brdflab scan
--instant``), so motion takes no wall time, and the plan is the Plan page's quick
first-measurement plan (:mod:`app.gui.quick_plan`, 16×16×32), so the whole demo takes seconds.

With a :class:`Measure` (``brdflab gui --demo --plans P --plan photos-20 --corpus C --material
F``) it measures instead as a lab does at MERL resolution: the Plan page lists the plan folder
``P`` and the demo picks the photo plan there, the simulated camera photographs the MERL
material ``F``, and the Reconstruct page runs the plan's method with the corpus ``C`` and
scores it against ``F`` (minutes on ``--rig sim``'s 5 Mpx camera).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from PySide6.QtCore import QEventLoop, QSettings, Qt, QTimer
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication, QPushButton

from core import merl, plans
from core.errors import BrdflabError
from devices.config import is_simulated

from .quick_plan import QUICK_GRID, quick_plan

#: The demo plan's grid: small enough that every step takes well under a second.
DEMO_GRID = QUICK_GRID
#: Window size of the screenshots.
SHOT_SIZE = (1280, 820)
#: The whole demo must end within this (seconds); each wait checks it.
DEFAULT_TIMEOUT_S = 120.0
PAGES = ("rig", "calibrate", "plan", "scan", "reconstruct", "export")


class DemoError(BrdflabError):
    """The demo could not finish a step (one line: which step, and why)."""


@dataclass(frozen=True)
class Measure:
    """What the demo measures instead of the quick plan (see the module notes).

    Attributes
    ----------
    plans : Path
        The plan folder the Plan page lists.
    plan : str
        The plan's name there (e.g. ``photos-20``).
    corpus : Path
        For the plan's method.
    material : str
        The simulated camera's sample: a MERL ``.binary`` file (or a model spec).
    """

    plans: Path
    plan: str
    corpus: Path
    material: str


def demo_plan(rig: str = "sim") -> plans.Plan:
    """The Plan page's quick plan (:func:`app.gui.quick_plan.quick_plan`), named ``demo``."""
    return quick_plan(rig, name="demo")


class Demo:
    """Drives one :class:`~app.gui.main_window.MainWindow` through a session.

    Parameters
    ----------
    window
        The window, shown.
    screenshots
        Folder for ``gui-<page>.png``.
    session
        New (absent or empty) folder the scan records into; the export lands in its
        ``reconstructions``.
    work
        Scratch folder (the calibration, an empty plan folder).
    timeout_s
        For the whole demo.
    log
        Receives one line per step.
    measure
        A photo plan, corpus and material to measure instead of the quick plan.
    """

    def __init__(
        self,
        window: Any,
        *,
        screenshots: Path,
        session: Path,
        work: Path,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        log: Callable[[str], None] | None = None,
        measure: Measure | None = None,
    ) -> None:
        self.w = window
        self.measure = measure
        self.shots = Path(screenshots)
        self.session = Path(session)
        self.work = Path(work)
        self.deadline = time.monotonic() + timeout_s
        self.timeout_s = timeout_s
        self.log = log or (lambda _line: None)
        self.saved: list[Path] = []
        self.exported: Path | None = None
        self.files: list[Path] = []

    # -- helpers --------------------------------------------------------------------------
    def wait(
        self, what: str, cond: Callable[[], bool], *, fail: Callable[[], str | None] | None = None
    ):
        """Run the event loop until ``cond()`` holds; a DemoError past the deadline or when
        ``fail()`` returns a reason (a page's error header)."""
        loop = QEventLoop()
        timer = QTimer()
        timer.setInterval(20)
        timer.timeout.connect(loop.quit)
        timer.start()
        try:
            while True:
                if cond():
                    return
                reason = fail() if fail is not None else None
                if reason:
                    raise DemoError(f"demo: {what}: {reason}")
                if time.monotonic() > self.deadline:
                    raise DemoError(
                        f"demo: timed out after {self.timeout_s:g} s waiting for {what}"
                    )
                loop.exec()
        finally:
            timer.stop()

    def settle(self, ms: int = 150) -> None:
        """Let queued signals, layouts and repaints happen."""
        loop = QEventLoop()
        QTimer.singleShot(ms, loop.quit)
        loop.exec()

    def page_error(self, key: str) -> Callable[[], str | None]:
        page = self.w.pages[key]

        def check() -> str | None:
            if page.header_state != "error":
                return None
            from PySide6.QtGui import QTextDocumentFragment

            return QTextDocumentFragment.fromHtml(page.header.text()).toPlainText()

        return check

    def go(self, key: str) -> Any:
        """Select the page in the step list, as the operator clicks it."""
        self.log(f"page {key}")
        row = list(self.w.pages).index(key)
        item = self.w.steps.item(row)
        rect = self.w.steps.visualItemRect(item)
        QTest.mouseClick(self.w.steps.viewport(), Qt.MouseButton.LeftButton, pos=rect.center())
        if self.w.steps.currentRow() != row:  # a click that missed (e.g. window not exposed)
            self.w.steps.setCurrentRow(row)
        page = self.w.pages[key]
        self.wait(f"the {key} page to show", page.isVisible)
        return page

    def shoot(self, key: str) -> Path:
        self.settle()
        path = self.shots / f"gui-{key}.png"
        if not self.w.grab().save(str(path), "PNG"):
            raise DemoError(f"demo: cannot write screenshot {path}")
        self.saved.append(path)
        self.log(f"screenshot {path}")
        return path

    # -- the session ----------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        self.shots.mkdir(parents=True, exist_ok=True)
        self.rig()
        self.calibrate()
        self.plan()
        self.scan()
        self.reconstruct()
        self.export()
        return {
            "screenshots": [str(p) for p in self.saved],
            "session": str(self.session),
            "exported": str(self.exported),
            "files": [str(p) for p in self.files],
        }

    def rig(self) -> None:
        page = self.go("rig")
        page.choose(self.w.state.rig_source)  # the rig the demo was asked for
        page.validate_button.click()  # the rig file, checked as the operator would
        self.wait("the rig file's validation", lambda: page.validation.text()[:1] in "✓✗")
        if not page.validation.text().startswith("✓"):
            raise DemoError(f"demo: the rig file does not validate: {page.validation.text()}")
        page.connect_button.click()
        self.wait(
            "the simulated rig to connect",
            lambda: self.w.state.rig is not None,
            fail=self.page_error("rig"),
        )
        panel = page.panels["turntable"]
        self.wait("the turntable's status", lambda: bool(panel.last))
        panel.home.click()
        self.wait(
            "the turntable to home",
            lambda: panel.last.get("homed") and not self.w.pool.busy("home-turntable"),
        )
        panel.target.setValue(20.0)
        panel.move.click()
        self.wait(
            "the turntable to reach 20°",
            lambda: (
                abs(panel.last.get("position", 0.0) - 20.0) < 0.05
                and not panel.last.get("moving", True)
                and not self.w.pool.busy("move-turntable")
            ),
        )
        self.shoot("rig")

    def calibrate(self) -> None:
        page = self.go("calibrate")
        page.folder.setText(str(self.work / "calibration"))
        self.wait("the Run calibration button", page.run_button.isEnabled)
        page.run_button.click()
        self.wait(
            "the calibration",
            lambda: page.result is not None and page.worker.done,
            fail=self.page_error("calibrate"),
        )
        highlights = [i for i, v in enumerate(page.shown_views) if v.step == "highlight"]
        if not highlights:
            raise DemoError("demo: the calibration showed no highlight view")
        page.views.setCurrentRow(highlights[len(highlights) // 2])  # outline and highlight
        page.accept_button.click()
        self.wait(
            "the calibration to be accepted",
            lambda: self.w.state.calibration is not None and page.saved is not None,
            fail=self.page_error("calibrate"),
        )
        self.shoot("calibrate")

    def plan(self) -> None:
        # As a new operator does: the quick first-measurement plan the page builds itself
        # (the plan folder is empty), never a plan file written behind the page's back.
        from .pages.plan import QUICK

        page = self.go("plan")
        listed = page.keys()
        if self.measure is not None:
            self.plan_from_folder(page, listed)
            return
        if QUICK not in listed:
            raise DemoError("demo: the plan page offers no quick first-measurement plan")
        page.list.setCurrentRow(listed.index(QUICK))
        self.plan_loaded(page, "the quick plan", lambda plan: plan.grid == DEMO_GRID)

    def plan_loaded(self, page: Any, what: str, chosen: Callable[[Any], bool]) -> None:
        """Wait for the picked plan to load and its arm angles to be planned; screenshot."""
        self.wait(
            f"{what} to load",
            lambda: (
                page.header_state == "done"
                and self.w.state.plan is not None
                and chosen(self.w.state.plan)
            ),
            fail=self.page_error("plan"),
        )
        self.wait(
            "the plan's arm angles",
            lambda: page.schedule is not None and page.schedule["plan"] is self.w.state.plan,
        )
        self.shoot("plan")

    def plan_from_folder(self, page: Any, listed: list[str]) -> None:
        """Pick the measure's plan in the plan folder's list, as the operator clicks it."""
        name = self.measure.plan
        keys = [k for k in listed if Path(k).stem == name]
        if not keys:
            raise DemoError(f"demo: the plan page lists no plan {name} in {self.measure.plans}")
        page.select(keys[0])
        self.plan_loaded(page, f"plan {name}", lambda plan: plan.name == name)

    def scan(self) -> None:
        page = self.go("scan")
        if self.measure is not None:
            page.material.setText(self.measure.material)
        page.session_dir.setText(str(self.session))
        self.wait("the Start button", page.start_button.isEnabled)
        page.start_button.click()
        self.wait(
            "the scan to start", lambda: page.worker is not None, fail=self.page_error("scan")
        )
        self.wait(
            "the scan to finish",
            lambda: page.worker.done and page.header_state == "done",
            fail=self.page_error("scan"),
        )
        self.wait(
            "the scan's previews",
            lambda: page.sphere.has_image and not self.w.pool.busy("scan-preview"),
        )
        if not page.frame.has_image:
            raise DemoError("demo: the scan showed no HDR frame")
        if self.w.state.session is None or self.w.state.measured is None:
            raise DemoError("demo: the scan finished without a session or measured table")
        self.shoot("scan")

    def reconstruct(self) -> None:
        page = self.go("reconstruct")
        from .pages.reconstruct import FROM_SCAN

        page.source.setCurrentText(FROM_SCAN)
        # The simulated camera's material, tabulated, as the reference for the metrics.
        if not page.truth_button.isEnabled():
            raise DemoError("demo: the session names no simulated material to compare with")
        page.truth_button.click()
        self.wait(
            "the reference to load",
            lambda: page.reference is not None,
            fail=self.page_error("reconstruct"),
        )
        method = "pullpush" if self.measure is None else self.w.state.plan.method
        page.method.setCurrentText(method)
        if page.method.currentText() != method:
            raise DemoError(f"demo: the {method} method is not registered")
        if self.measure is not None:
            page.corpus.setText(str(self.measure.corpus))
        page.run_button.click()
        self.wait(
            "the reconstruction",
            lambda: page.result is not None and page.run_button.isEnabled(),
            fail=self.page_error("reconstruct"),
        )
        self.shoot("reconstruct")

    def export(self) -> None:
        page = self.go("export")
        from .pages.export import RECONSTRUCTION

        page.what.setCurrentText(RECONSTRUCTION)
        self.wait("the export button", page.session_button.isEnabled)
        page.session_button.click()
        self.wait(
            "the export",
            lambda: page.header_state == "done" and not self.w.pool.busy("export"),
            fail=self.page_error("export"),
        )
        binaries = [p for p in page.written if p.suffix == ".binary"]
        if not binaries:
            raise DemoError("demo: the export wrote no MERL file")
        missing = {".exr", ".png", ".html"} - page.kinds()
        if missing:
            raise DemoError(f"demo: the export wrote no {', '.join(sorted(missing))} file")
        self.files = list(page.written)
        self.wait(
            "the written previews",
            lambda: all(pane.has_image for pane in page.panes.values()),
            fail=self.page_error("export"),
        )
        self.exported = binaries[0]
        back = merl.load(self.exported)  # what a user of the file would do
        got = self.w.state.reconstruction
        if back.values.shape != got.values.shape:
            raise DemoError(f"demo: {self.exported} reads back as {back.values.shape}")
        self.shoot("export")


def button(page: Any, text: str) -> QPushButton:
    """The page's push button labelled ``text`` (for buttons the page keeps no name for)."""
    for b in page.findChildren(QPushButton):
        if b.text() == text:
            return b
    raise DemoError(f"demo: no {text!r} button on the {page.title} page")


def check_session_folder(session: Path) -> None:
    if session.exists() and (not session.is_dir() or any(session.iterdir())):
        raise DemoError(f"{session}: the demo scans into a new folder; this one is not empty")


def run_demo(
    *,
    rig: str = "sim",
    screenshots: str | Path,
    session: str | Path,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    log: Callable[[str], None] | None = None,
    measure: Measure | None = None,
) -> dict[str, Any]:
    """Open the window, run the demo session, close the window (joining every worker).

    Needs a QApplication. Returns the screenshots, the session and the exported file;
    raises :class:`DemoError` (one line) when a step fails or the time runs out.
    """
    from devices.clock import FakeClock

    from .main_window import MainWindow

    if not is_simulated(rig):
        raise DemoError("the demo runs on a simulated rig only (--rig sim or sim-small)")
    session = Path(session).resolve()
    check_session_folder(session)
    if QApplication.instance() is None:
        raise DemoError("the demo needs a QApplication")
    with tempfile.TemporaryDirectory(prefix="brdflab-demo-") as tmp:
        work = Path(tmp)
        # Its own settings: the demo neither reads nor changes the operator's window state
        # and recent sessions.
        settings = QSettings(str(work / "gui.ini"), QSettings.Format.IniFormat)
        plan_folder = measure.plans if measure is not None else work / "plans"
        window = MainWindow(
            rig=rig, settings=settings, plan_folder=str(plan_folder), clock=FakeClock()
        )
        try:
            window.resize(*SHOT_SIZE)
            window.show()
            demo = Demo(
                window,
                screenshots=Path(screenshots),
                session=session,
                work=work,
                timeout_s=timeout_s,
                log=log,
                measure=measure,
            )
            demo.wait("the window to show", window.isVisible)
            return demo.run()
        finally:
            window.close()
            window.deleteLater()
