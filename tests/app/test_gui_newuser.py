"""What a new operator meets, offscreen: a fresh machine's first plan and its scan time, the
θh axis labels, a corpus for the methods that need one, and a device failing mid-scan."""

from __future__ import annotations

import numpy as np
import pytest

from app.gui.images import theta_h_ticks
from app.gui.pages.plan import DENSE, QUICK
from app.gui.quick_plan import QUICK_GRID
from app.gui.scan_source import scan_source
from core.acquisition.session import Session
from core.materials import corpus as corpora
from core.materials.models.registry import parse_spec
from core.reconstruction.reconstruct import sample
from core.tabulate import tabulate
from devices.cameras.sim_camera import SimCamera
from devices.clock import FakeClock
from devices.errors import DeviceError

from .gui_window import make_window
from .sim_plan import tiny_plan
from .test_gui import nominal_calibration

WAIT_MS = 15000
SCAN_WAIT_MS = 90000


@pytest.fixture
def window(qtbot, tmp_path):
    w = make_window(qtbot, tmp_path, plan_folder="no-plans-yet")
    yield w
    w.close()


def test_a_fresh_machine_offers_a_quick_first_plan_with_its_scan_time(window, qtbot):
    page = window.show_page("plan")
    # No plan files: the quick plan comes first, and the header says to pick it.
    assert page.keys() == [QUICK, DENSE]
    assert "quick first measurement" in page.header.text() and "hundreds" in page.header.text()
    page.list.setCurrentRow(0)
    qtbot.waitUntil(
        lambda: page.schedule is not None and page.schedule["plan"] is window.state.plan,
        timeout=WAIT_MS,
    )
    plan = window.state.plan
    assert plan.grid == QUICK_GRID and 100 <= np.unique(plan.bins).size <= 300
    sched = page.schedule["schedule"]
    # A first measurement in well under a minute of rig time, shown before Start.
    assert sched.angles_deg.size <= 8 and sched.estimated_s < 60
    assert "estimated time" in page.schedule_text.text() and sched.unreachable.size == 0
    assert page.header_state == "done"
    assert window.pages["scan"].start_button.isEnabled()


def test_the_theta_h_histogram_labels_do_not_crowd(window, qtbot):
    n = QUICK_GRID.n_th
    sparse = [x for x, _ in theta_h_ticks(n, sparse=True)]
    assert np.min(np.diff(sparse)) >= 0.2 * n  # the dense labels are 0.07·n apart near 0
    page = window.show_page("plan")
    page.list.setCurrentRow(0)
    qtbot.waitUntil(lambda: page.header_state == "done", timeout=WAIT_MS)
    axis = page.bars.getAxis("bottom")
    assert [label for _, label in axis._tickLevels[0]] == ["0°", "5°", "20°", "45°", "90°"]


@pytest.fixture(scope="module")
def measured():
    plan = tiny_plan()
    truth = tabulate(parse_spec("ggx(roughness=0.2,fresnel=gold)").eval, plan.grid, name="gold")
    return plan, truth, sample(truth, plan, noise=0.01, rng=np.random.default_rng(5))


def test_pca_asks_for_a_corpus_and_build_corpus_makes_one_on_the_grid(
    window, qtbot, tmp_path, measured
):
    plan, truth, table = measured
    window.state.set_plan(plan)
    window.state.set_measured(table)
    page = window.show_page("reconstruct")
    page.corpus_source = "synthetic:24"
    page.corpus_root = tmp_path / "corpora"
    page.method.setCurrentText("pca")
    assert page.corpus_build.isEnabled() and "Build corpus" in page.header.text()
    page.run_button.click()  # no corpus yet: told what to do, nothing started
    assert page.header_state == "error" and "needs a corpus" in page.header.text()
    assert page.worker is None
    page.corpus_build.click()
    qtbot.waitUntil(lambda: bool(page.corpus.text()), timeout=WAIT_MS)
    built = corpora.load(page.corpus.text())
    assert built.grid == plan.grid and len(built.names) == 24
    page.set_reference(truth)
    page.run_button.click()
    qtbot.waitUntil(lambda: page.result is not None, timeout=WAIT_MS)
    assert page.header_state == "done" and page.result["result"].meta["method"] == "pca"
    assert np.isfinite(page.result["metrics"]["relative_rms"])
    # Pressing it again reuses the corpus on disk instead of building it again.
    mtime = (built.path / corpora.JSON_NAME).stat().st_mtime_ns
    page.corpus_build.click()
    qtbot.waitUntil(lambda: page.corpus_build.isEnabled(), timeout=WAIT_MS)
    assert (built.path / corpora.JSON_NAME).stat().st_mtime_ns == mtime


def test_a_camera_failing_mid_scan_is_reported_and_the_session_resumes(
    window, qtbot, tmp_path, monkeypatch
):
    plan = tiny_plan()
    window.state.set_plan(plan)
    page = window.show_page("scan")
    real = SimCamera.capture_bracket
    calls = {"n": 0}

    def failing(self, *args, **kw):
        calls["n"] += 1
        if calls["n"] > 3:  # the white reference and a couple of arm angles, then silence
            raise DeviceError("camera: no reply from the camera (USB unplugged?)")
        return real(self, *args, **kw)

    monkeypatch.setattr(SimCamera, "capture_bracket", failing)
    folder = tmp_path / "session"
    src = scan_source(
        plan, rig="sim-small", session=folder, clock=FakeClock(), calibration=nominal_calibration()
    )
    worker = page.start_source(src)
    qtbot.waitUntil(lambda: worker.done, timeout=SCAN_WAIT_MS)
    # A clear message on the page and in the status bar; the window stays usable.
    assert page.header_state == "error" and "no reply from the camera" in page.header.text()
    assert any("no reply from the camera" in t for t in page.messages.texts())
    assert "no reply from the camera" in window.status.text()
    assert page.start_button.isEnabled() and not page.abort_button.isEnabled()
    session = Session.open(folder)
    done = len(session.finished())
    assert session.state != "finished" and done < 5
    # The header says how to go on; the session is the window's (and File → Recent's).
    assert "press <b>Start</b> to resume" in page.header.text()
    assert window.state.session == folder
    assert window.recent_menu.actions()[0].text() == str(folder)
    # The camera answers again: the session resumes where it stopped and finishes.
    monkeypatch.setattr(SimCamera, "capture_bracket", real)
    worker = window.resume_session(clock=FakeClock())
    qtbot.waitUntil(lambda: worker.done, timeout=SCAN_WAIT_MS)
    assert page.header_state == "done", page.header.text()
    assert Session.open(folder).state == "finished"
    assert len(Session.open(folder).journal()) == 5
    # A next scan is offered a fresh folder, not the finished one (it would skip every angle).
    page.on_shown()
    assert page.session_dir.text() and page.session_dir.text() != str(folder)


def test_the_file_row_follows_the_source_and_the_simulated_sample_is_the_reference(
    window, qtbot, measured
):
    from app.gui.pages.reconstruct import FROM_FILE, FROM_SCAN

    _plan, truth, table = measured
    page = window.show_page("reconstruct")
    page.source.setCurrentText(FROM_SCAN)
    assert not page.file.isEnabled() and not page.sample_it.isEnabled()
    page.source.setCurrentText(FROM_FILE)
    assert page.file.isEnabled() and page.sample_it.isEnabled()
    page.source.setCurrentText(FROM_SCAN)
    # No session, or a real sample: nothing simulated to compare with.
    assert not page.truth_button.isEnabled()
    window.state.set_measured(table)
    window.state.set_session(None, {"material": {"spec": "ggx(roughness=0.2,fresnel=gold)"}})
    assert page.truth_button.isEnabled()
    page.truth_button.click()
    qtbot.waitUntil(lambda: page.reference is not None, timeout=WAIT_MS)
    assert page.reference.grid == table.grid and window.state.reference is page.reference
    valid = table.grid.valid
    assert np.allclose(page.reference.values[:, valid], truth.values[:, valid], equal_nan=True)
