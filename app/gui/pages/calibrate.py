"""Calibrate: photograph the sphere and its highlights on the rig, see the fitted outline and
highlight over each view, read the residuals, then accept (the Scan page uses it) or redo.

The procedure is :func:`core.acquisition.calibration.procedure.calibrate`, set up on the rig by
:func:`app.scan_runner.open_calibration` and iterated by a worker; each view arrives
tone-mapped (on the worker thread) with its fit, and is drawn here with pyqtgraph items: the
outline as a circle, the highlight as a cross. An accepted calibration goes into
:class:`~app.gui.state.AppState` and is written to its folder; the window's settings remember
it per rig name, so the next session on that rig starts with it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QListWidget,
    QListWidgetItem,
    QPlainTextEdit,
    QProgressBar,
    QPushButton,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from core.acquisition.calibration.files import check_rig
from core.acquisition.calibration.procedure import Calibrated, CalibrationImage, residual_lines
from core.progress import Progress

from ...scan_runner import open_calibration
from ..calibration_store import ACCEPTED, load_calibration, remembered_key, save_calibration
from ..images import hdr_rgb8
from ..state import AppState
from ..user_folders import stamped_folder
from ..workers import Worker, WorkerPool
from .base import Page

#: The progress bar before a calibration ran (or after one stopped without a result).
IDLE_FORMAT = "no views yet"


@dataclass
class View:
    """One photographed view, ready to draw: tone-mapped image and its fit (pixels)."""

    step: str
    angle_deg: float
    rgb8: np.ndarray
    outline: tuple[float, float, float] | None = None  # u, v, radius
    highlight: tuple[float, float] | None = None  # u, v

    @property
    def label(self) -> str:
        return f"{self.step} at arm {self.angle_deg:+.1f}°"


def default_folder(rig_name: str) -> Path:
    """A fresh folder for a calibration's photographs, under the user data folder."""
    return stamped_folder("calibrations", rig_name)


def fresh_folder(path: Path) -> Path:
    """``path`` if absent or empty, else the first free ``path-2``, ``path-3``, … beside it
    (a redo never mixes its photographs with the last run's)."""
    path = Path(path)
    n = 1
    candidate = path
    while candidate.exists() and (not candidate.is_dir() or any(candidate.iterdir())):
        n += 1
        candidate = path.with_name(f"{path.name}-{n}")
    return candidate


class CalibrationJob:
    """The calibration on a rig, as a generator a worker iterates (see the module notes).

    Parameters
    ----------
    rig
        The connected :class:`~app.rig_link.RigLink` (used, not closed) or ``"sim"`` / a rig
        file (connected for this calibration only).
    folder
        Where the photographs go.
    clock
        For the simulated rig's drivers.
    """

    def __init__(self, rig: Any, folder: Path, *, clock: Any = None) -> None:
        self.rig, self.folder, self.clock = rig, Path(folder), clock
        self._run: Any = None

    def stop(self) -> None:
        """Stop the rig's axes (an abort callback; any thread)."""
        run = self._run
        stop = getattr(run, "stop", None) if run is not None else None
        if stop is not None:
            stop()
        elif hasattr(self.rig, "stop_all"):
            self.rig.stop_all()

    def events(self, worker: Any) -> Iterator[tuple[str, Any]]:
        self._run = open_calibration(
            self.rig,
            self.folder,
            clock=self.clock,
            log=lambda line: worker.report(("log", line)),
        )
        with self._run as run:
            for ev in run.events:
                if isinstance(ev, CalibrationImage):
                    outline = None
                    if ev.outline is not None:
                        u, v = (float(x) for x in ev.outline.centre_px)
                        outline = (u, v, float(ev.outline.radius_px))
                    yield (
                        "view",
                        View(ev.step, ev.angle_deg, hdr_rgb8(ev.image), outline, ev.highlight_px),
                    )
                elif isinstance(ev, Progress):
                    yield ("progress", (ev.done, ev.total, ev.message))
                elif isinstance(ev, Calibrated):
                    yield ("calibrated", (ev.calibration, residual_lines(ev.calibration)))


class CameraView(QWidget):
    """A camera image with the fitted sphere outline (circle) and highlight (cross) over it."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.title = QLabel("<b>camera view</b>")
        self.view = pg.GraphicsLayoutWidget()
        self.view.setBackground("#202024")
        self.box = self.view.addViewBox(lockAspect=True, enableMouse=False, enableMenu=False)
        self.box.invertY(True)  # image row 0 at the top
        self.image = pg.ImageItem(axisOrder="row-major")
        self.outline = pg.PlotDataItem(pen=pg.mkPen("#3fd0ff", width=2))
        self.centre = pg.ScatterPlotItem(size=8, symbol="o", brush=None, pen="#3fd0ff")
        self.highlight = pg.ScatterPlotItem(
            size=18, symbol="+", brush="#ff4fd8", pen=pg.mkPen("#ff4fd8", width=2)
        )
        for item in (self.image, self.outline, self.centre, self.highlight):
            self.box.addItem(item)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.title)
        lay.addWidget(self.view, 1)
        self.setMinimumSize(240, 200)
        self.shown: View | None = None

    def show_view(self, view: View | None, *, outline: tuple[float, float, float] | None = None):
        """Draw ``view``; ``outline`` (the sphere's fit) is drawn on highlight views too."""
        self.shown = view
        if view is None:
            self.image.clear()
            for item in (self.outline, self.centre, self.highlight):
                item.setData([], [])
            self.title.setText("<b>camera view</b>")
            return
        self.image.setImage(np.ascontiguousarray(view.rgb8), autoLevels=False, levels=(0, 255))
        self.box.autoRange(padding=0.02)
        circle = view.outline or outline
        # Fits are in pixel coordinates with centres at integers; the image item's pixel u
        # spans [u, u + 1), so its centre is at u + 0.5.
        if circle is not None:
            u, v, r = circle
            t = np.linspace(0.0, 2 * np.pi, 181)
            self.outline.setData(u + 0.5 + r * np.cos(t), v + 0.5 + r * np.sin(t))
            self.centre.setData([u + 0.5], [v + 0.5])
        else:
            self.outline.setData([], [])
            self.centre.setData([], [])
        if view.highlight is not None:
            self.highlight.setData([view.highlight[0] + 0.5], [view.highlight[1] + 0.5])
        else:
            self.highlight.setData([], [])
        self.title.setText(f"<b>{view.label}</b> (HDR, log tone-mapped)")

    @property
    def has_image(self) -> bool:
        return self.image.image is not None


class CalibratePage(Page):
    title = "2 · Calibrate"

    def __init__(self, state: AppState, pool: WorkerPool, parent: QWidget | None = None) -> None:
        super().__init__(state, pool, parent)
        self.folder = QLineEdit()
        self.folder.setToolTip("a new folder for the calibration's photographs and its file")
        self.run_button = QPushButton("Run calibration")
        self.run_button.clicked.connect(self.run)
        self.abort_button = QPushButton("Abort")
        self.abort_button.clicked.connect(self.abort)
        self.accept_button = QPushButton("Accept")
        self.accept_button.setToolTip("scans use this calibration (remembered for this rig)")
        self.accept_button.clicked.connect(self.accept)
        self.redo_button = QPushButton("Redo")
        self.redo_button.setToolTip("drop this result and photograph again")
        self.redo_button.clicked.connect(self.redo)
        self.save_button = QPushButton("Save…")
        self.save_button.setToolTip("write the calibration as a JSON file")
        self.save_button.clicked.connect(self._ask_save)
        self.load_button = QPushButton("Load…")
        self.load_button.setToolTip("a calibration file, or a session folder's calibration")
        self.load_button.clicked.connect(self._ask_load)
        self.progress = QProgressBar()
        self.progress.setFormat(IDLE_FORMAT)  # not "0 / 1 views" before anything ran
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.step_text = QLabel("")
        form = QFormLayout()
        form.addRow("Calibration folder:", self.folder)
        self.body.addLayout(form)
        row = QHBoxLayout()
        for b in (self.run_button, self.abort_button, self.accept_button, self.redo_button):
            row.addWidget(b)
        row.addWidget(self.progress, 1)
        row.addWidget(self.save_button)
        row.addWidget(self.load_button)
        self.body.addLayout(row)
        self.body.addWidget(self.step_text)

        self.camera = CameraView()
        self.views = QListWidget()
        self.views.currentRowChanged.connect(self._view_selected)
        self.residuals = QPlainTextEdit()
        self.residuals.setReadOnly(True)
        self.residuals.setPlaceholderText("residuals appear here when the calibration is done")
        self.nominal = QLabel()
        self.nominal.setTextFormat(Qt.TextFormat.RichText)
        self.nominal.setAlignment(Qt.AlignmentFlag.AlignTop)
        self.nominal.setWordWrap(True)
        side = QWidget()
        lay = QVBoxLayout(side)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(QLabel("<b>Views</b>"))
        lay.addWidget(self.views, 2)
        lay.addWidget(QLabel("<b>Residuals</b>"))
        lay.addWidget(self.residuals, 2)
        lay.addWidget(self.nominal, 1)
        split = QSplitter()
        split.addWidget(self.camera)
        split.addWidget(side)
        split.setSizes([640, 420])
        self.body.addWidget(split, 1)

        self.worker: Worker | None = None
        self.job: CalibrationJob | None = None
        #: The views of the last run, in order; and the sphere's outline (u, v, r).
        self.shown_views: list[View] = []
        self.outline: tuple[float, float, float] | None = None
        #: The last result (run or loaded), not yet accepted unless it is state.calibration.
        self.result: Any = None
        self.result_lines: list[str] = []
        self.saved: Path | None = None
        state.rig_changed.connect(self._rig_changed)
        self._buttons()
        self.on_shown()

    # -- state ------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self.worker is not None and not self.worker.done

    def _rig_name(self) -> str:
        cfg = self.state.rig_config()
        return cfg.name if cfg is not None else str(self.state.rig_source)

    def _buttons(self) -> None:
        busy = self.running
        self.run_button.setEnabled(not busy and self.state.rig is not None)
        self.abort_button.setEnabled(busy)
        pending = self.result is not None and self.result is not self.state.calibration
        self.accept_button.setEnabled(not busy and pending)
        self.redo_button.setEnabled(not busy and self.result is not None)
        self.save_button.setEnabled(not busy and self.result is not None)
        self.load_button.setEnabled(not busy)

    def on_shown(self) -> None:
        self._show_nominal()
        self._buttons()
        if self.running:
            return
        if self.state.rig is None:
            self.set_header(
                "Connect a rig on the <b>Rig</b> page first; then <b>Run calibration</b> "
                "photographs the sphere and its highlights. (Or <b>Load…</b> a calibration.)"
                + self._current()
            )
            return
        if not self.folder.text().strip():
            self.folder.setText(str(default_folder(self._rig_name())))
        if self.state.calibration is not None:
            self.set_header(
                "Scans use the accepted calibration" + self._current() + ". <b>Redo</b> or "
                "<b>Run calibration</b> to measure it again, or go on to <b>Plan</b>.",
                "done",
            )
        elif self.result is not None:
            self.set_header(
                "Check the outline, the highlights and the residuals, then <b>Accept</b> or "
                "<b>Redo</b>."
            )
        else:
            self.set_header(
                "Put the sample sphere in view and press <b>Run calibration</b>: it photographs "
                "the sphere lit from both sides (outline), the highlight at several arm angles "
                "(arm zero and tilt) and the white reference (radiometric scale). Without it, "
                "scans calibrate themselves before the first arm angle."
            )

    def _current(self) -> str:
        cal = self.state.calibration
        if cal is None:
            return ""
        src = f" ({self.saved})" if self.saved is not None else ""
        return f" of rig <b>{cal.rig or self._rig_name()}</b>{src}"

    def _show_nominal(self) -> None:
        cfg = self.state.rig_config()
        if cfg is None:
            self.nominal.setText("")
            return
        g = cfg.geometry
        cam = g.camera
        rows = [
            ("sphere diameter", f"{g.sphere_diameter_mm:g} mm"),
            ("camera distance", f"{g.camera_distance_mm:g} mm"),
            ("light-arm radius", f"{g.light_arm_radius_mm:g} mm"),
            (
                "light",
                f"{g.light_diameter_mm:g} mm across" if g.light_diameter_mm > 0 else "a point",
            ),
            ("camera", f"{cam.width}×{cam.height} px, f = {cam.fx:g} px"),
            ("exposures", ", ".join(f"{t:g}" for t in g.exposure_ladder_s) + " s"),
        ]
        table = "".join(f"<tr><td>{k}&nbsp;&nbsp;</td><td>{v}</td></tr>" for k, v in rows)
        self.nominal.setText(f"<b>Nominal geometry of {cfg.name}</b><table>{table}</table>")

    def _rig_changed(self) -> None:
        cfg = self.state.rig_config()
        cal = self.state.calibration
        if cfg is not None and cal is not None and cal.rig is not None and cal.rig != cfg.name:
            # Another rig's geometry would bin this rig's photographs wrongly.
            self.state.set_calibration(None)
            self.result = None
            self.message(f"the calibration of rig {cal.rig} does not apply to rig {cfg.name}")
        self.on_shown()
        settings = self.state.settings
        if cfg is None or settings is None or self.state.calibration is not None:
            return
        remembered = settings.value(remembered_key(cfg.name))
        if remembered:
            self.load(remembered, accept=True)

    # -- running ----------------------------------------------------------------------------
    def run(self) -> Worker | None:
        """Photograph and fit (a worker); each view shows as it arrives."""
        if self.running or self.state.rig is None:
            return None
        folder = self.folder.text().strip()
        if not folder:
            self.set_header("Choose a folder for the calibration first.", "error")
            return None
        path = fresh_folder(Path(folder))
        if path != Path(folder):
            self.folder.setText(str(path))
        self.job = CalibrationJob(self.state.rig, path, clock=self.state.clock)
        self.shown_views = []
        self.views.clear()
        self.outline = None
        self.result, self.result_lines = None, []
        self.residuals.clear()
        self.camera.show_view(None)
        self.progress.setRange(0, 0)
        self.step_text.setText("connecting…")
        self.worker = self.pool.start(
            self.job.events,
            name="calibrate",
            motion=True,
            on_abort=[self.job.stop],
            on_yielded=self._event,
            on_errored=self._failed,
            on_finished=self._finished,
        )
        self._buttons()
        self.set_header("Calibrating… (<b>Abort</b> stops the arm)", "busy")
        return self.worker

    def abort(self) -> None:
        if self.running:
            self.step_text.setText("abort requested")
            self.worker.abort()

    def _event(self, ev: tuple[str, Any]) -> None:
        kind, payload = ev
        if kind == "view":
            view: View = payload
            if view.outline is not None:
                self.outline = view.outline
            self.shown_views.append(view)
            item = QListWidgetItem(view.label)
            self.views.addItem(item)
            self.views.setCurrentRow(self.views.count() - 1)  # shows it
        elif kind == "progress":
            done, total, message = payload
            self.progress.setFormat("%v / %m views")
            self.progress.setRange(0, max(total, 1))
            self.progress.setValue(done)
            self.step_text.setText(message)
        elif kind == "calibrated":
            self._show_result(*payload)
        elif kind == "log":
            self.step_text.setText(str(payload))

    def _view_selected(self, row: int) -> None:
        if 0 <= row < len(self.shown_views):
            self.camera.show_view(self.shown_views[row], outline=self.outline)

    def _show_result(self, cal: Any, lines: list[str]) -> None:
        self.result, self.result_lines = cal, list(lines)
        self.residuals.setPlainText("\n".join(lines))
        warn = any("WARNING" in line for line in lines)
        self.residuals.setStyleSheet("color: #fc6" if warn else "")

    def _failed(self, err: BaseException) -> None:
        self.error(err, "calibration")
        self.set_header(
            f"The calibration stopped: {err}<br>Check that the sphere is in view and lit, then "
            "<b>Redo</b>.",
            "error",
        )

    def _finished(self) -> None:
        worker = self.worker
        if self.result is not None:
            self.progress.setValue(self.progress.maximum())
        else:
            self.progress.setFormat(IDLE_FORMAT)
            self.progress.setRange(0, 1)
            self.progress.setValue(0)
        if worker is not None and worker.aborted:
            self.step_text.setText("aborted")
            self.set_header("Calibration aborted. <b>Run calibration</b> to start again.", "error")
        elif self.result is not None:
            self.step_text.setText("done")
            self.set_header(
                "Calibrated. Check the outline and highlights over the views and the residuals, "
                "then <b>Accept</b> (scans use it) or <b>Redo</b>."
            )
        self._buttons()

    # -- accept / redo / save / load --------------------------------------------------------
    def accept(self) -> None:
        """Make the result the calibration scans use, write it, remember it for the rig."""
        cal = self.result
        if cal is None or self.running:
            return
        if cal.rig is None:
            cal = dataclasses.replace(cal, rig=self._rig_name())
            self.result = cal
        self.state.set_calibration(cal)
        folder = Path(self.folder.text().strip() or default_folder(self._rig_name()))
        self.pool.start(
            save_calibration,
            cal,
            folder / ACCEPTED,
            name="calibration-save",
            on_returned=lambda path, rig=cal.rig: self._remember(rig, path),
            on_errored=lambda err: self.error(err, "saving the calibration"),
        )
        self._buttons()
        self.set_header(
            f"Accepted: scans on rig <b>{cal.rig}</b> use this calibration. Go on to <b>Plan</b>.",
            "done",
        )
        self.message(f"calibration of rig {cal.rig} accepted")

    def _remember(self, rig: str, path: Path) -> None:
        self.saved = Path(path)
        if self.state.settings is not None:
            self.state.settings.setValue(remembered_key(rig), str(path))
        self.message(f"calibration written to {path}")

    def redo(self) -> None:
        """Drop the result (and an accepted calibration), then photograph again."""
        if self.running:
            return
        if self.result is not None and self.result is self.state.calibration:
            self.state.set_calibration(None)
        self.result, self.result_lines = None, []
        self.residuals.clear()
        if self.state.rig is not None:
            self.run()
        else:
            self.on_shown()

    def _ask_save(self) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self, "Save calibration", "calibration.json", "Calibration (*.json)"
        )
        if path:
            self.save(path)

    def save(self, path: str | Path) -> None:
        if self.result is None:
            return
        self.pool.start(
            save_calibration,
            self.result,
            Path(path),
            name="calibration-save",
            on_returned=lambda p: self.message(f"calibration saved: {p}"),
            on_errored=lambda err: self.error(err, "saving the calibration"),
        )

    def _ask_load(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "Load calibration", "", "Calibration (*.json);;All files (*)"
        )
        if path:
            self.load(path)

    def load(self, path: str | Path, *, accept: bool = False) -> None:
        """Read a calibration file (or a session folder's); ``accept`` makes it current."""
        path = Path(path)
        self.pool.start(
            load_calibration,
            path,
            name="calibration-load",
            on_returned=lambda cal: self._loaded(cal, path, accept),
            on_errored=lambda err: self.error(err, "loading the calibration"),
        )

    def _loaded(self, cal: Any, path: Path, accept: bool) -> None:
        rig = self._rig_name() if self.state.rig is not None else None
        if rig is not None:
            try:
                check_rig(cal, rig, where=str(path))
            except Exception as err:  # another rig's calibration: said, not used
                self.error(err, "calibration")
                return
        self._show_result(cal, residual_lines(cal))
        self.saved = path
        if accept:
            self.state.set_calibration(cal)
            self.message(f"using the calibration of rig {cal.rig or rig} from {path}")
        else:
            self.message(f"calibration loaded from {path}: Accept to use it")
        self.on_shown()
