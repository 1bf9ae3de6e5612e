"""The Calibrate page, offscreen: run the calibration on the simulated rig, see each view with
its outline and highlight, the residuals; accept (remembered for the rig), redo, abort,
save and load."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.gui.calibration_store import ACCEPTED, remembered_key
from app.gui.main_window import MainWindow
from core.acquisition.calibration.files import read_calibration
from devices.clock import FakeClock

from .gui_window import make_window
from .sim_plan import tiny_plan

WAIT_MS = 60000  # a calibration on the sim rig takes a few seconds; generous for slow CI


def connect(qtbot, w: MainWindow) -> None:
    w.pages["rig"].connect_button.click()
    qtbot.waitUntil(lambda: w.state.rig is not None, timeout=WAIT_MS)


@pytest.fixture
def window(qtbot, tmp_path):
    w = make_window(qtbot, tmp_path, clock=FakeClock())
    yield w
    w.close()


def test_calibrating_shows_views_with_fits_and_residuals_then_accept_is_remembered(
    window, qtbot, tmp_path
):
    page = window.show_page("calibrate")
    assert not page.run_button.isEnabled() and "Rig" in page.header.text()
    connect(qtbot, window)
    assert page.run_button.isEnabled() and not page.accept_button.isEnabled()
    folder = tmp_path / "cal"
    page.folder.setText(str(folder))
    page.run_button.click()
    qtbot.waitUntil(lambda: page.worker is not None and page.worker.done, timeout=WAIT_MS)
    assert page.result is not None, page.header.text()
    # Two outline views, six highlights, the white reference; each drawn as it came.
    steps = [v.step for v in page.shown_views]
    assert steps == ["sphere"] * 2 + ["highlight"] * 6 + ["reference"]
    assert page.views.count() == 9 and page.camera.has_image
    u, v, r = page.outline
    assert abs(u - 79.5) < 1 and abs(v - 59.5) < 1 and 45 < r < 56  # the sim's 203 px sphere
    highlight = next(i for i, view in enumerate(page.shown_views) if view.step == "highlight")
    page.views.setCurrentRow(highlight)
    shown = page.camera.shown
    hx, _hy = page.camera.highlight.getData()
    assert shown.highlight is not None and hx[0] == pytest.approx(shown.highlight[0] + 0.5)
    ox, oy = page.camera.outline.getData()
    assert np.allclose(np.hypot(ox - u - 0.5, oy - v - 0.5), r)  # the outline over it too
    text = page.residuals.toPlainText()
    assert "outline residual" in text and "arm zero offset" in text and "radiometric" in text
    assert page.accept_button.isEnabled() and window.state.calibration is None

    page.accept_button.click()
    assert window.state.calibration is page.result and window.state.calibration.rig == "sim-small"
    qtbot.waitUntil(lambda: (folder / ACCEPTED).is_file(), timeout=WAIT_MS)
    qtbot.waitUntil(lambda: page.saved is not None, timeout=WAIT_MS)
    assert window.settings.value(remembered_key("sim-small")) == str(folder / ACCEPTED)
    back = read_calibration(folder / ACCEPTED)
    assert back.to_dict() == window.state.calibration.to_dict()
    assert page.header_state == "done" and not page.accept_button.isEnabled()
    window.state.set_plan(tiny_plan())
    scan = window.show_page("scan")
    assert "accepted calibration of rig sim-small" in scan.source_label.text()
    window.close()

    # The next window on the same rig starts with it.
    again = make_window(qtbot, tmp_path, clock=FakeClock())
    try:
        assert again.state.calibration is None
        connect(qtbot, again)
        qtbot.waitUntil(lambda: again.state.calibration is not None, timeout=WAIT_MS)
        assert again.state.calibration.to_dict() == back.to_dict()
        assert again.pages["calibrate"].header_state == "done"
    finally:
        again.close()


def test_abort_stops_the_calibration(window, qtbot, tmp_path):
    page = window.show_page("calibrate")
    connect(qtbot, window)
    page.folder.setText(str(tmp_path / "cal"))
    worker = page.run()
    qtbot.waitUntil(lambda: len(page.shown_views) >= 1, timeout=WAIT_MS)
    page.abort_button.click()
    qtbot.waitUntil(lambda: worker.done, timeout=WAIT_MS)
    assert worker.aborted and page.result is None
    assert page.header_state == "error" and "aborted" in page.header.text()
    assert len(page.shown_views) < 9 and page.run_button.isEnabled()
    assert not window.state.rig.status()["turntable"]["moving"]


def test_load_save_other_rigs_and_redo(window, qtbot, tmp_path):
    page = window.show_page("calibrate")
    connect(qtbot, window)
    other = {
        "schema": 1,
        "rig": "bench-2",
        "intrinsics": [8000.0, 8000.0, 159.5, 119.5],
        "distortion": [],
        "sphere": {"centre_mm": [0.0, 0.0, 1000.0], "radius_mm": 12.7},
        "arm": {"zero_offset_deg": 0.5, "tilt_deg": [0.0, 0.0]},
        "radiometry": None,
        "residuals": {},
    }
    path = tmp_path / "other.json"
    path.write_text(json.dumps(other))
    page.load(path)
    qtbot.waitUntil(lambda: any("bench-2" in t for t in page.messages.texts()), timeout=WAIT_MS)
    assert page.result is None and window.state.calibration is None
    mine = tmp_path / "mine.json"
    path.write_text(json.dumps({**other, "rig": "sim-small"}))
    page.load(path)
    qtbot.waitUntil(lambda: page.result is not None, timeout=WAIT_MS)
    assert page.accept_button.isEnabled() and "zero offset +0.500°" in page.residuals.toPlainText()
    page.save(mine)
    qtbot.waitUntil(mine.is_file, timeout=WAIT_MS)
    assert read_calibration(mine).arm_zero_offset_deg == 0.5
    page.load(tmp_path / "missing.json")
    qtbot.waitUntil(
        lambda: any("missing.json" in t for t in page.messages.texts()), timeout=WAIT_MS
    )
    page.folder.setText(str(tmp_path / "accepted"))
    page.accept_button.click()
    assert window.state.calibration is page.result
    qtbot.waitUntil(lambda: (tmp_path / "accepted" / ACCEPTED).is_file(), timeout=WAIT_MS)
    page.redo_button.click()  # drops the accepted one and photographs again, in a new folder
    assert window.state.calibration is None and page.result is None and page.running
    assert page.folder.text() == str(tmp_path / "accepted-2")
    page.abort()
    qtbot.waitUntil(lambda: page.worker.done, timeout=WAIT_MS)
    page.load(mine, accept=True)
    qtbot.waitUntil(lambda: window.state.calibration is not None, timeout=WAIT_MS)
    # Another rig (the sim's file, renamed, applied on the Rig page) drops the calibration.
    rig_page, first = window.pages["rig"], window.state.rig
    edited = rig_page.editor.toPlainText().replace('name = "sim-small"', 'name = "sim-b"')
    rig_page.editor.setPlainText(edited)
    rig_page.apply_button.click()
    qtbot.waitUntil(lambda: window.state.rig not in (None, first), timeout=WAIT_MS)
    assert window.state.rig.config.name == "sim-b" and window.state.calibration is None
    assert any("does not apply to rig sim-b" in t for t in page.messages.texts())
