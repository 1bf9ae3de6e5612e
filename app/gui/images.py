"""Preview images for the pages: numpy renders (worker-safe) and the widgets that show them.

The ``*_rgb8`` functions and :func:`incidence_curves` are plain numpy over
:mod:`core.output.preview` and run in workers; the ``*Pane`` widgets only hand a finished uint8
array (or the curves) to pyqtgraph, which is cheap on the GUI thread.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from core.brdf import TabulatedBrdf
from core.output import preview
from core.tabulate import fill_up_theta_d

#: θh ticks (degrees) of slice and plan plots; the axis is the table's √ index space.
THETA_H_TICKS = (0.5, 2, 5, 10, 20, 30, 45, 60, 90)
#: Fewer θh labels for narrow axes: roughly evenly spaced in the √-index space.
THETA_H_TICKS_SPARSE = (0, 5, 20, 45, 90)
#: HDR frames show this fraction of their bright end and above (three decades).
HDR_DECADES_FLOOR = 1e-3
#: θo values of the incidence-plane plot: centres of equal arcs over (−90°, 90°), 0.5° apart.
INCIDENCE_SAMPLES = 360
#: The incidence-plane plot's BRDF axis spans this many decades below the peak (log scale).
INCIDENCE_DECADES = 4
#: Room above the incidence-plane plot's peak for its legend, a fraction of the range shown.
INCIDENCE_HEADROOM = 0.22
#: Each channel's curve: legend name and colour (readable on the dark plot background).
CHANNEL_PENS = (("red", "#ff6060"), ("green", "#4fd84f"), ("blue", "#70a0ff"))


def sphere_rgb8(brdf: TabulatedBrdf, *, size: int = 192, partial: bool = False) -> np.ndarray:
    """A lit sphere, tone-mapped, uint8 (size, size, 3).

    ``partial`` (a table still filling) looks up the nearest bin: trilinear lookups would
    spread each hole over its eight neighbours and black out most of the sphere.
    """
    interpolation = "nearest" if partial else "trilinear"
    if partial:  # photos fill thin θd slices: show each bin what the nearest slice measured
        brdf = brdf.with_values(along_theta_d(brdf.values))
    return preview.to_srgb8(preview.sphere(brdf, size=size, interpolation=interpolation))


def along_theta_d(values: np.ndarray) -> np.ndarray:
    """A table still filling, each unmeasured bin given the measured value below it in θd
    (same θh, φd), else the one above: for a preview only. A photo plan's photos each fill a
    slice a few θd bins thick, and a lit sphere of the bins alone is mostly black."""
    known = np.all(np.isfinite(values), axis=0)
    up = fill_up_theta_d(values, known)
    down = fill_up_theta_d(values[:, :, ::-1], known[:, ::-1])[:, :, ::-1]
    return np.where(np.isfinite(up), up, down)


def polar_rgb8(brdf: TabulatedBrdf, *, theta_i_deg: float = 45.0, size: int = 480) -> np.ndarray:
    """The incidence-plane polar plot (log scale) as drawn by :func:`core.output.preview.polar`."""
    return preview.polar(brdf, theta_i=np.radians(theta_i_deg), size=size).image


@dataclass(frozen=True, eq=False)
class IncidenceCurves:
    """The BRDF in the plane of incidence at one θi, per channel, for :class:`IncidencePane`.

    Attributes
    ----------
    theta_i_deg : float
    theta_o_deg : ndarray, shape (n,)
        Signed outgoing angle in degrees, as :func:`core.output.preview.polar` has it:
        positive on the mirror side (the mirror direction is θo = θi), negative towards the
        light.
    values : ndarray, shape (n, 3)
        BRDF in 1/sr per channel (R, G, B); NaN where unmeasured.
    """

    theta_i_deg: float
    theta_o_deg: np.ndarray
    values: np.ndarray


def incidence_curves(
    brdf: TabulatedBrdf, *, theta_i_deg: float = 45.0, samples: int = INCIDENCE_SAMPLES
) -> IncidenceCurves:
    """The incidence-plane curves of a table (worker-safe): θo sampled and the table looked up
    (trilinear) exactly as :func:`core.output.preview.polar` does for ``brdflab render --view
    polar``."""
    theta_o = ((np.arange(samples) + 0.5) / samples - 0.5) * np.pi
    wi, wo = preview.incidence_plane(np.radians(theta_i_deg), theta_o)
    return IncidenceCurves(float(theta_i_deg), np.degrees(theta_o), brdf.eval_trilinear(wi, wo))


def hdr_rgb8(radiance: np.ndarray) -> np.ndarray:
    """A merged HDR frame (H, W, 3) linear radiance, tone-mapped to sRGB uint8 (H, W, 3).

    A specular sphere's highlight is decades above its body, so the frame is log-compressed
    (:func:`core.output.preview.log_compress`) before the sRGB curve
    (:func:`core.output.preview.to_srgb8`).
    """
    img = np.asarray(radiance, dtype=np.float64)
    peak = np.max(img, axis=-1)
    lit = peak[np.isfinite(peak) & (peak > 0)]
    if lit.size:
        # Three decades below the bright end are shown; below that is sensor noise, which
        # the log would otherwise lift into a speckled background.
        floor = float(np.percentile(lit, 99.9)) * HDR_DECADES_FLOOR
        img = np.where(img > floor, img, 0.0)
    return preview.to_srgb8(preview.log_compress(img))


def theta_h_ticks(n_th: int, *, sparse: bool = False) -> list[tuple[float, str]]:
    """Ticks in the θh √-index space labelled in degrees (θh = 90°·(i/n)²).

    ``sparse``: :data:`THETA_H_TICKS_SPARSE`, at least 0.22·n_th apart (for narrow axes).
    """
    degrees = THETA_H_TICKS_SPARSE if sparse else THETA_H_TICKS
    return [(np.sqrt(d / 90.0) * n_th, f"{d:g}°") for d in degrees]


def log_ticks(low: float, high: float) -> list[list[tuple[float, str]]]:
    """Ticks of a log axis over [low, high] (log10 units), labelled with plain values: every
    decade, and 2 and 5 times it (labelled too where the axis spans under three decades)."""
    major: list[tuple[float, str]] = []
    minor: list[tuple[float, str]] = []
    short = high - low < 3.0
    for k in range(int(np.floor(low)), int(np.ceil(high)) + 1):
        for m in (1, 2, 5):
            at = float(k + np.log10(m))
            if low <= at <= high:
                if m == 1 or short:
                    major.append((at, f"{m * 10.0**k:g}"))
                else:
                    minor.append((at, ""))
    return [major, minor]


class ImagePane(QWidget):
    """A titled image that keeps its aspect, for spheres and polar plots (no axes)."""

    def __init__(self, title: str, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.title = QLabel(f"<b>{title}</b>")
        self.view = pg.GraphicsLayoutWidget()
        self.view.setBackground("#202024")
        self.box = self.view.addViewBox(lockAspect=True, enableMouse=False, enableMenu=False)
        self.box.invertY(True)  # image row 0 is the top
        self.item = pg.ImageItem(axisOrder="row-major")
        self.box.addItem(self.item)
        self.placeholder = QLabel("nothing to show yet")
        self.placeholder.setStyleSheet("color: gray")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.title)
        lay.addWidget(self.view, 1)
        lay.addWidget(self.placeholder)
        self.setMinimumSize(180, 180)

    def set_image(self, rgb8: np.ndarray | None) -> None:
        if rgb8 is None:
            self.item.clear()
            self.placeholder.show()
            return
        self.item.setImage(np.ascontiguousarray(rgb8), autoLevels=False, levels=(0, 255))
        self.box.autoRange(padding=0.02)
        self.placeholder.hide()

    @property
    def has_image(self) -> bool:
        return self.item.image is not None


class SlicePane(QWidget):
    """The θh × θd slice with axes: θd across in degrees, θh up in its √ index space."""

    def __init__(self, title: str = "θh × θd slice (φd = 90°, log scale)", parent=None) -> None:
        super().__init__(parent)
        self.title = QLabel(f"<b>{title}</b>")
        self.plot = pg.PlotWidget(enableMenu=False)  # no mouse: no context menu (costly)
        self.plot.setBackground("#202024")
        self.plot.setLabel("bottom", "θd (degrees)")
        self.plot.setLabel("left", "θh")
        self.plot.setMouseEnabled(False, False)
        self.plot.hideButtons()
        # Room above the plot: the 90° label sits on its top edge and was cut in half.
        self.plot.getPlotItem().setContentsMargins(0, 8, 4, 0)
        self.item = pg.ImageItem(axisOrder="row-major")
        self.plot.addItem(self.item)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.title)
        lay.addWidget(self.plot, 1)
        self.setMinimumSize(220, 180)

    def set_image(self, rgb8: np.ndarray | None) -> None:
        if rgb8 is None:
            self.item.clear()
            return
        n_th = rgb8.shape[0]
        self.item.setImage(np.ascontiguousarray(rgb8), autoLevels=False, levels=(0, 255))
        # Columns span θd 0..90° linearly; rows stay in index space, labelled in degrees.
        self.item.setRect(0.0, 0.0, 90.0, float(n_th))
        self.plot.getAxis("left").setTicks([theta_h_ticks(n_th)])
        self.plot.setRange(xRange=(0, 90), yRange=(0, n_th), padding=0)

    @property
    def has_image(self) -> bool:
        return self.item.image is not None


class IncidencePane(QWidget):
    """The BRDF in the plane of incidence: a curve per channel against signed θo, with axes
    in degrees and 1/sr (log scale: a specular lobe stands decades above the diffuse body), a
    legend, and the directions of the light and of its mirror marked."""

    def __init__(self, title: str = "incidence plane", parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.base_title = title
        self.title = QLabel(f"<b>{title}</b>")
        self.plot = pg.PlotWidget(enableMenu=False)  # no mouse: no context menu (costly)
        self.plot.setBackground("#202024")
        self.plot.setLabel("bottom", "θo (degrees)")
        self.plot.setLabel("left", "BRDF (1/sr)")
        self.plot.setLogMode(x=False, y=True)
        self.plot.setMouseEnabled(False, False)
        self.plot.hideButtons()
        self.plot.showGrid(x=True, y=True, alpha=0.2)
        self.plot.getPlotItem().setContentsMargins(0, 8, 8, 0)
        self.plot.getAxis("bottom").setTicks([[(d, f"{d}°") for d in range(-90, 91, 30)]])
        self.plot.getAxis("left").enableAutoSIPrefix(False)  # values in 1/sr, never "×0.001"
        # One row across the top, in the headroom above the peak (INCIDENCE_HEADROOM).
        self.legend = self.plot.addLegend(
            offset=(6, 2), colCount=len(CHANNEL_PENS), labelTextColor="#dddddd"
        )
        self.curves = [
            self.plot.plot(name=name, pen=pg.mkPen(colour, width=2), connect="finite")
            for name, colour in CHANNEL_PENS
        ]
        marks = pg.mkPen("#9a9aa0", width=1, style=Qt.PenStyle.DashLine)
        label = {"position": 0.06, "color": "#c8c8cc", "anchors": [(0.5, 0), (0.5, 0)]}
        #: Vertical lines at θo = −θi (back towards the light) and θo = θi (the mirror).
        self.light_line = pg.InfiniteLine(angle=90, pen=marks, label="light", labelOpts=label)
        self.mirror_line = pg.InfiniteLine(angle=90, pen=marks, label="mirror", labelOpts=label)
        for line in (self.light_line, self.mirror_line):
            line.setVisible(False)
            self.plot.addItem(line, ignoreBounds=True)
        self.plot.setXRange(-90, 90, padding=0)
        #: The curves shown (None before any).
        self.data: IncidenceCurves | None = None
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.title)
        lay.addWidget(self.plot, 1)
        self.setMinimumSize(220, 180)

    def set_curves(self, data: IncidenceCurves | None) -> None:
        self.data = data
        if data is None:
            for curve in self.curves:
                curve.setData([], [])
            for line in (self.light_line, self.mirror_line):
                line.setVisible(False)
            self.title.setText(f"<b>{self.base_title}</b>")
            return
        values = np.asarray(data.values, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            shown = np.where(values > 0, values, np.nan)  # no log of 0; NaN leaves a gap
        for channel, curve in enumerate(self.curves):
            curve.setData(data.theta_o_deg, shown[:, channel])
        self.light_line.setValue(-data.theta_i_deg)
        self.mirror_line.setValue(data.theta_i_deg)
        for line in (self.light_line, self.mirror_line):
            line.setVisible(True)
        self.title.setText(f"<b>{self.base_title}, θi = {data.theta_i_deg:g}° (log scale)</b>")
        finite = shown[np.isfinite(shown)]
        if finite.size:
            top = float(np.log10(finite.max()))
            low = max(float(np.log10(finite.min())), top - INCIDENCE_DECADES)
            span = max(top - low, 0.3)
            low, high = low - 0.05 * span, top + INCIDENCE_HEADROOM * span
            self.plot.getAxis("left").setTicks(log_ticks(low, high))
            self.plot.setYRange(low, high, padding=0)
        self.plot.setXRange(-90, 90, padding=0)

    @property
    def has_image(self) -> bool:
        return self.data is not None
