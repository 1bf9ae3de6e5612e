"""The arm angles of a scan: planned for the Plan page, and drawn on a polar plot.

:func:`schedule_for` asks :func:`app.scan_estimate.schedule_scan` what the scan runner will ask
(the rig's bench, its turntable limits, arm speed and exposure ladder; the calibrated bench when a
calibration was accepted), in a worker. :class:`ArmPolar` draws the answer seen from above: the
sphere at the centre, the camera below it, each chosen arm angle as a spoke to the light, numbered
in sweep order, and the arc the soft limits forbid.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from core.plans import Plan
from devices.config import RigConfig, load_rig

from ..scan_estimate import schedule_scan


def format_duration(seconds: float) -> str:
    """``1 h 02 min``, ``12 min 05 s`` or ``45 s``."""
    s = max(0, round(float(seconds)))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    if h:
        return f"{h} h {m:02d} min"
    if m:
        return f"{m} min {sec:02d} s"
    return f"{sec} s"


def schedule_for(
    rig: RigConfig | str, plan: Plan, *, calibration: Any = None, start_deg: float = 0.0
) -> dict[str, Any]:
    """The scan planner's arm angles for ``plan`` on ``rig`` (worker thread).

    Parameters
    ----------
    rig : RigConfig or str
        A connected rig's config, or ``"sim"`` / a rig file (its nominal bench).
    plan : Plan
    calibration : RigCalibration, keyword-only
        An accepted calibration: plan with its bench instead of the nominal one.
    start_deg : float, keyword-only
        Where the arm is (the sweep starts at the nearer end).

    Returns
    -------
    dict
        ``schedule`` (:class:`core.acquisition.arm_angles.ScanSchedule`), ``plan``, ``rig`` (name),
        ``limits`` (low, high) degrees, ``calibrated`` (bool).
    """
    config = rig if isinstance(rig, RigConfig) else load_rig(rig)
    bench = None if calibration is None else calibration.bench(config.geometry.bench())
    schedule = schedule_scan(config, plan, bench=bench, start_deg=start_deg)
    limits = config.geometry.limits["turntable"]
    return {
        "schedule": schedule,
        "plan": plan,
        "rig": config.name,
        "limits": (float(limits.low), float(limits.high)),
        "calibrated": calibration is not None,
    }


def arm_xy(angles_deg: np.ndarray, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Plot coordinates of the light seen from above: angle 0 towards the camera (down),
    positive angles counter-clockwise."""
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    return radius * np.sin(a), -radius * np.cos(a)


class ArmPolar(QWidget):
    """The chosen arm angles on a polar plot (pyqtgraph), seen from above the bench."""

    def __init__(self, title: str = "arm angles (seen from above)", parent=None) -> None:
        super().__init__(parent)
        self.title = QLabel(f"<b>{title}</b>")
        # A bare view box (no axes, no menu): cheaper to build than a PlotWidget.
        self.view = pg.GraphicsLayoutWidget()
        self.view.setBackground("#202024")
        self.plot = self.view.addViewBox(lockAspect=True, enableMouse=False, enableMenu=False)
        self.plot.setRange(xRange=(-1.35, 1.35), yRange=(-1.45, 1.3), padding=0)
        self._static: list[Any] = []
        self._items: list[Any] = []
        self._draw_frame()
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.title)
        lay.addWidget(self.view, 1)
        self.setMinimumSize(220, 200)
        self.angles = np.empty(0)

    def _add(self, item: Any, *, static: bool = False) -> Any:
        self.plot.addItem(item)
        (self._static if static else self._items).append(item)
        return item

    def _draw_frame(self) -> None:
        ring = np.linspace(0.0, 360.0, 361)
        for r in (0.5, 1.0):
            x, y = arm_xy(ring, r)
            self._add(pg.PlotDataItem(x, y, pen=pg.mkPen("#444a55", width=1)), static=True)
        for a in range(-180, 180, 45):
            x, y = arm_xy(np.array([a]), 1.12)
            label = pg.TextItem(f"{a}°", color="#8a93a6", anchor=(0.5, 0.5))
            label.setPos(float(x[0]), float(y[0]))
            self._add(label, static=True)
        self._add(pg.ScatterPlotItem([0.0], [0.0], size=16, brush="#c9a227", pen=None), static=True)
        cam = pg.ScatterPlotItem([0.0], [-1.3], size=14, symbol="s", brush="#9fb3d9", pen=None)
        self._add(cam, static=True)
        text = pg.TextItem("camera", color="#9fb3d9", anchor=(0.5, 0.0))
        text.setPos(0.0, -1.33)
        self._add(text, static=True)

    def show_schedule(
        self, angles_deg: np.ndarray, *, limits: tuple[float, float] | None = None
    ) -> None:
        """Draw ``angles_deg`` (degrees, in sweep order) and the arc outside ``limits``."""
        for item in self._items:
            self.plot.removeItem(item)
        self._items = []
        self.angles = np.asarray(angles_deg, dtype=np.float64)
        if limits is not None and limits[1] - limits[0] < 360.0:
            arc = np.linspace(limits[1], limits[0] + 360.0, 90)
            x, y = arm_xy(arc, 1.0)
            self._add(pg.PlotDataItem(x, y, pen=pg.mkPen("#a33", width=5)))
        if self.angles.size == 0:
            return
        xs, ys = arm_xy(self.angles, 1.0)
        spokes_x = np.column_stack([np.zeros_like(xs), xs, np.full_like(xs, np.nan)]).ravel()
        spokes_y = np.column_stack([np.zeros_like(ys), ys, np.full_like(ys, np.nan)]).ravel()
        self._add(
            pg.PlotDataItem(spokes_x, spokes_y, pen=pg.mkPen("#6f9be0", width=1), connect="finite")
        )
        # Sweep order as colour: first angle light, last dark.
        lut = pg.colormap.get("viridis").getLookupTable(0.25, 1.0, max(2, self.angles.size))
        brushes = [pg.mkBrush(*lut[i][:3]) for i in range(self.angles.size)][::-1]
        self._add(pg.ScatterPlotItem(xs, ys, size=9, brush=brushes, pen=None))
        if self.angles.size <= 24:  # numbers stay legible on small plans only
            for i, (x, y) in enumerate(zip(*arm_xy(self.angles, 0.88), strict=True), start=1):
                label = pg.TextItem(str(i), color="#dde", anchor=(0.5, 0.5))
                label.setPos(float(x), float(y))
                self._add(label)

    @property
    def n_angles(self) -> int:
        return int(self.angles.size)
