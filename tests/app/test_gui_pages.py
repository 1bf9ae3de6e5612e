"""The pages' newer parts, offscreen: the rig-file editor, the arm angles on the Plan page,
and the Export page's EXR slices and report."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from app.gui import rig_editor
from app.gui.arm_polar import arm_xy, format_duration
from app.gui.pages.plan import is_ours, method_label
from core import plans
from core.acquisition.arm_angles import Timing, plan_scan
from core.acquisition.hdr import read_exr
from core.errors import ConfigError
from core.materials.models.registry import parse_spec
from core.tabulate import tabulate
from devices.config import load_rig
from devices.sim.turntable import TurntableSimulator

from .sim_plan import GRID, tiny_plan

WAIT_MS = 15000


# -- the rig file -------------------------------------------------------------------------------


def test_the_rig_page_shows_the_rig_file_and_validation_names_the_bad_key(window, qtbot):
    page = window.pages["rig"]
    text = page.editor.toPlainText()
    assert text == rig_editor.read_text("sim-small") and 'name = "sim-small"' in text
    assert "shipped" in page.file_label.text() and not page.revert_button.isEnabled()
    page.validate_button.click()
    qtbot.waitUntil(lambda: page.validation.text()[:1] in "✓✗", timeout=WAIT_MS)
    assert (
        page.validation.text().startswith("✓") and "rig <b>sim-small</b>" in page.validation.text()
    )
    page.editor.setPlainText(text.replace("fx = 8000.0", "fx = -8000.0"))
    assert "edited, not saved" in page.file_label.text() and page.revert_button.isEnabled()
    page.validate_button.click()
    qtbot.waitUntil(lambda: page.validation.text().startswith("✗"), timeout=WAIT_MS)
    assert (
        "sim-small.toml: geometry.camera.fx: expected a positive number" in page.validation.text()
    )
    assert any("geometry.camera.fx" in t for t in page.messages.texts())
    page.revert_button.click()
    assert page.editor.toPlainText() == text


def test_save_as_never_overwrites_a_shipped_rig_and_chooses_the_new_file(window, qtbot, tmp_path):
    page = window.pages["rig"]
    shipped = rig_editor.builtin_rig("sim-small")
    before = shipped.read_bytes()
    edited = page.editor.toPlainText().replace("Simulated rig with", "Edited rig with")
    page.editor.setPlainText(edited)
    page.save_as(shipped)
    qtbot.waitUntil(lambda: page.validation.text().startswith("✗"), timeout=WAIT_MS)
    assert "never overwritten" in page.validation.text()
    assert shipped.read_bytes() == before
    with pytest.raises(ConfigError, match="never overwritten"):
        rig_editor.save_text(edited, shipped.parent / "new-rig.toml")  # nor the folder
    target = tmp_path / "rigs" / "mine.toml"
    page.save_as(target)
    qtbot.waitUntil(lambda: page.source() == str(target), timeout=WAIT_MS)
    assert target.read_text() == edited == page.editor.toPlainText()
    assert "edited, not saved" not in page.file_label.text()
    assert load_rig(target).description.startswith("Edited rig with")
    assert window.state.rig_source == str(target)


def test_apply_reconnects_the_simulated_rig_with_the_edited_file(window, qtbot):
    page = window.pages["rig"]
    page.connect_button.click()
    qtbot.waitUntil(lambda: window.state.rig is not None, timeout=WAIT_MS)
    first = window.state.rig
    assert first.config.roles["turntable"].settings["speed_deg_s"] == 20.0
    text = page.editor.toPlainText()
    page.editor.setPlainText(
        text.replace("speed_deg_s = 20.0", "speed_deg_s = 35.0").replace(
            "turntable = [-170.0, 170.0]", "turntable = [-150.0, 160.0]"
        )
    )
    page.apply_button.click()
    qtbot.waitUntil(
        lambda: window.state.rig is not None and window.state.rig is not first, timeout=WAIT_MS
    )
    link = window.state.rig
    assert link.simulated and link.connected
    assert link.config.roles["turntable"].settings["speed_deg_s"] == 35.0
    assert link.axes["turntable"].limits.high == 160.0  # the edited soft limits drive it
    assert page.panels["turntable"].target.maximum() == 160.0
    assert "edited rig file" in page.header.text() and page.header_state == "done"
    assert not first.connected  # the old link (and its simulators) closed
    # A broken edit is refused before anything is disconnected.
    page.editor.setPlainText(text.replace("[stage]", "[stage]\nbogus = 1"))
    page.apply_button.click()
    qtbot.waitUntil(lambda: page.validation.text().startswith("✗"), timeout=WAIT_MS)
    assert "unknown key stage.bogus" in page.validation.text()
    assert window.state.rig is link and link.connected


def test_reset_alarm_clears_a_drive_alarm_in_a_worker(window, qtbot, monkeypatch):
    page = window.pages["rig"]
    page.connect_button.click()
    qtbot.waitUntil(lambda: window.state.rig is not None, timeout=WAIT_MS)
    link = window.state.rig
    sim = next(s for s in link.simulators if isinstance(s, TurntableSimulator))
    panel = page.panels["turntable"]
    assert panel.reset.isEnabled()
    assert not page.panels["stage"].reset.isEnabled()  # the Zaber driver has no alarm reset
    sim.raise_alarm(17)
    qtbot.waitUntil(lambda: "ALARM 17" in panel.status.text(), timeout=WAIT_MS)
    axis, threads = link.axes["turntable"], []
    real = axis.reset_alarm

    def spy():
        threads.append(threading.get_ident())
        return real()

    monkeypatch.setattr(axis, "reset_alarm", spy)
    panel.reset.click()
    qtbot.waitUntil(
        lambda: any("turntable: alarm 17 reset" in t for t in page.messages.texts()),
        timeout=WAIT_MS,
    )
    assert not sim.axis.alarm
    assert threads and threads[0] != threading.get_ident()  # not on the GUI thread
    cmd = sim.map.address("command")
    assert [r.values for r in sim.writes() if r.address == cmd] == [(sim.map.commands.reset,)]
    qtbot.waitUntil(lambda: "ALARM" not in panel.status.text(), timeout=WAIT_MS)


# -- the plan's arm angles ----------------------------------------------------------------------


def test_the_plan_page_shows_the_planners_arm_angles_and_time(window, qtbot):
    plan = tiny_plan()
    page = window.pages["plan"]
    window.show_page("plan")
    page.show_plan(plan)
    qtbot.waitUntil(lambda: page.schedule is not None, timeout=WAIT_MS)
    sched = page.schedule["schedule"]
    # What the scan runner plans on the sim rig's nominal bench (not connected): its soft
    # limits, arm speed and exposure ladder.
    cfg = load_rig("sim-small")
    timing = Timing(speed_deg_s=20.0, exposures_s=tuple(cfg.geometry.exposure_ladder_s))
    want = plan_scan(cfg.geometry.bench(), plan, limits_deg=(-170.0, 170.0), timing=timing)
    assert np.array_equal(sched.angles_deg, want.angles_deg) and want.angles_deg.size == 5
    assert page.polar.n_angles == 5 and np.array_equal(page.polar.angles, want.angles_deg)
    assert sched.estimated_s == pytest.approx(want.estimated_s)
    text = page.schedule_text.text()
    assert "<b>5</b>" in text and format_duration(want.estimated_s) in text
    assert "nominal geometry" in text and "unreachable" in text
    assert sched.unreachable.size == 0


def test_schedule_helpers():
    assert format_duration(45.2) == "45 s"
    assert format_duration(725) == "12 min 05 s"
    assert format_duration(3720) == "1 h 02 min"
    x, y = arm_xy(np.array([0.0, 90.0]))
    assert np.allclose([x[0], y[0]], [0.0, -1.0]) and np.allclose([x[1], y[1]], [1.0, 0.0])
    assert method_label("pca") == "Our few-sample method (log-PCA)"


def test_unreachable_bins_are_reported(window, qtbot):
    rng = np.random.default_rng(3)
    plan = plans.Plan("wide", "test", GRID, rng.choice(GRID.size, 400, replace=False))
    page = window.pages["plan"]
    page.show_plan(plan)
    qtbot.waitUntil(lambda: page.schedule is not None, timeout=WAIT_MS)
    sched = page.schedule["schedule"]
    assert sched.unreachable.size > 0
    assert f"{sched.unreachable.size:,} bins no arm angle sees" in page.schedule_text.text()


# -- export -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def gold():
    return tabulate(parse_spec("ggx(roughness=0.2,fresnel=gold)").eval, GRID, name="gold")


def test_export_all_writes_merl_exr_slices_previews_and_the_report(window, qtbot, gold, tmp_path):
    window.state.set_reconstruction(gold)
    page = window.show_page("export")
    assert page.all_button.isEnabled() and not page.session_button.isEnabled()
    page.export_all(tmp_path / "out")
    qtbot.waitUntil(lambda: page.header_state == "done", timeout=WAIT_MS)
    assert page.kinds() == {".binary", ".exr", ".png", ".html"}
    exrs = [p for p in page.written if p.suffix == ".exr"]
    assert len(exrs) >= 4 and all(p.parent == tmp_path / "out" for p in page.written)
    radiance, _meta = read_exr(exrs[0])
    assert radiance.shape[:2] == (GRID.n_th, GRID.n_td) and np.isfinite(radiance).any()
    report = next(p for p in page.written if p.suffix == ".html").read_text()
    assert "gold" in report and "http" not in report.split("<body", 1)[1].split("src=")[0]


def test_export_exr_and_report_buttons_write_their_files(window, qtbot, gold, tmp_path):
    window.state.set_reconstruction(gold)
    window.state.reference = gold
    page = window.show_page("export")
    page.export_exr(tmp_path)
    qtbot.waitUntil(lambda: page.header_state == "done", timeout=WAIT_MS)
    assert page.kinds() == {".exr"}
    page.export_report(tmp_path / "r.html")
    qtbot.waitUntil(lambda: (tmp_path / "r.html").is_file(), timeout=WAIT_MS)
    qtbot.waitUntil(lambda: not window.pool.busy("export"), timeout=WAIT_MS)
    assert "relative" in (tmp_path / "r.html").read_text().lower()  # metrics vs the reference
    page.export_exr(tmp_path / "missing" / "deeper")  # folders are created
    qtbot.waitUntil(lambda: (tmp_path / "missing" / "deeper").is_dir(), timeout=WAIT_MS)


def test_a_pca_plan_is_listed_as_our_few_sample_method(window, tmp_path):
    folder = tmp_path / "plans"
    folder.mkdir()
    rng = np.random.default_rng(4)
    plans.Plan("pca-100", "pca", GRID, rng.choice(GRID.size, 100, replace=False)).save(
        folder / "pca-100.npz"
    )
    plans.Plan("cwb", "cwb", GRID, rng.choice(GRID.size, 300, replace=False)).save(
        folder / "cwb.npz"
    )
    page = window.pages["plan"]
    page.refresh()
    texts = [page.list.item(i).text() for i in range(page.list.count())]
    assert any(t.startswith("pca-100 — Our few-sample method (log-PCA)") for t in texts)
    assert any(t.startswith("cwb — CWB") for t in texts)
    assert "Our few-sample method</b> is listed: pca-100" in page.header.text()
    assert is_ours("pca") and not is_ours("cwb")
