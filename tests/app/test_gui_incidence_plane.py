"""The Reconstruct page's incidence-plane plot: a pyqtgraph plot of the reconstruction's curves."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

from app.gui.images import INCIDENCE_SAMPLES, IncidencePane, log_ticks
from app.gui.pages.reconstruct import tabulate_spec
from core import plans
from core.grid import Grid
from core.output import preview
from core.reconstruction.reconstruct import sample

SMALL = Grid(16, 16, 32)
WAIT_MS = 60000


def test_the_incidence_plane_is_a_labelled_log_plot_of_the_reconstruction(window, qtbot):
    truth = tabulate_spec("ggx(roughness=0.2,fresnel=gold)", SMALL)
    valid = np.flatnonzero(SMALL.valid.ravel())
    rng = np.random.default_rng(5)
    plan = plans.Plan("half", "test", SMALL, rng.choice(valid, valid.size // 2, replace=False))
    window.state.set_plan(plan)
    window.state.set_measured(sample(truth, plan))
    page = window.show_page("reconstruct")
    pane = page.polar
    assert isinstance(pane, IncidencePane) and isinstance(pane.plot, pg.PlotWidget)
    assert not pane.has_image
    page.method.setCurrentText("pullpush")
    page.run_button.click()
    qtbot.waitUntil(lambda: page.result is not None, timeout=WAIT_MS)
    assert pane.has_image and "θi = 45°" in pane.title.text()

    # The curves are the reconstruction's, sampled as `brdflab render --view polar` samples it.
    result = window.state.reconstruction
    want = preview.polar(result, theta_i=np.radians(45.0), samples=INCIDENCE_SAMPLES)
    items = pane.plot.getPlotItem().listDataItems()
    assert [c.name() for c in items] == ["red", "green", "blue"]
    for channel, curve in enumerate(items):
        x, y = curve.getOriginalDataset()
        assert np.allclose(x, np.degrees(want.theta_o))
        assert np.allclose(y, want.values[:, channel], equal_nan=True)
        assert np.nanmax(y) > 10 * np.nanmin(y)  # a gold lobe: decades, hence the log axis
    # Its peak is in the mirror direction, marked on the plot with the light's.
    peak = np.degrees(want.theta_o[np.nanargmax(want.values[:, 0])])
    assert abs(peak - 45.0) < 10.0
    assert pane.mirror_line.value() == 45.0 and pane.light_line.value() == -45.0
    assert pane.mirror_line.isVisible() and pane.light_line.isVisible()

    # Axes a user can read: degrees across, 1/sr up on a log scale, and a legend.
    left, bottom = pane.plot.getAxis("left"), pane.plot.getAxis("bottom")
    assert "θo" in bottom.labelText and "degrees" in bottom.labelText
    assert "BRDF" in left.labelText and left.labelUnits == "" and "1/sr" in left.labelText
    assert left.logMode and not bottom.logMode
    assert [label.text for _sample, label in pane.legend.items] == ["red", "green", "blue"]
    (x0, x1), (y0, y1) = pane.plot.viewRange()
    assert (x0, x1) == (-90.0, 90.0)
    top = np.log10(np.nanmax(want.values))
    assert y0 < top < y1  # the peak is in view, with room above it for the legend

    page.polar.set_curves(None)
    assert not pane.has_image and not pane.mirror_line.isVisible()


def test_log_ticks_label_decades_and_their_2_and_5_on_a_short_axis():
    major, minor = log_ticks(-2.1, -0.2)
    assert [label for _at, label in major] == ["0.01", "0.02", "0.05", "0.1", "0.2", "0.5"]
    assert np.allclose([at for at, _ in major], np.log10([0.01, 0.02, 0.05, 0.1, 0.2, 0.5]))
    assert minor == []
    major, minor = log_ticks(-2.0, 1.5)  # three decades and more: only the decades labelled
    assert [label for _at, label in major] == ["0.01", "0.1", "1", "10"]
    assert all(label == "" for _at, label in minor) and len(minor) == 7
