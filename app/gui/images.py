"""Preview images for the pages: numpy renders (worker-safe) and the widgets that show them.

The ``*_rgb8`` functions are plain numpy over :mod:`core.output.preview` and run in workers; the
``*Pane`` widgets only hand a finished uint8 array to pyqtgraph, which is cheap on the GUI
thread.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from core.brdf import TabulatedBrdf
from core.output import preview

#: θh ticks (degrees) of slice and plan plots; the axis is the table's √ index space.
THETA_H_TICKS = (0.5, 2, 5, 10, 20, 30, 45, 60, 90)
#: Fewer θh labels for narrow axes: roughly evenly spaced in the √-index space.
THETA_H_TICKS_SPARSE = (0, 5, 20, 45, 90)
#: HDR frames show this fraction of their bright end and above (three decades).
HDR_DECADES_FLOOR = 1e-3


def sphere_rgb8(brdf: TabulatedBrdf, *, size: int = 192, partial: bool = False) -> np.ndarray:
    """A lit sphere, tone-mapped, uint8 (size, size, 3).

    ``partial`` (a table still filling) looks up the nearest bin: trilinear lookups would
    spread each hole over its eight neighbours and black out most of the sphere.
    """
    interpolation = "nearest" if partial else "trilinear"
    return preview.to_srgb8(preview.sphere(brdf, size=size, interpolation=interpolation))


def polar_rgb8(brdf: TabulatedBrdf, *, theta_i_deg: float = 45.0, size: int = 480) -> np.ndarray:
    """The incidence-plane polar plot (log scale) as drawn by :func:`core.output.preview.polar`."""
    return preview.polar(brdf, theta_i=np.radians(theta_i_deg), size=size).image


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
