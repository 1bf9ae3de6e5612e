"""The operator's window, offscreen: pages, rig, emergency stop, workers, scan, reconstruct."""

from __future__ import annotations

import hashlib
import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QSettings, QTimer

from app.gui.main_window import MainWindow
from app.gui.pages.plan import DENSE, QUICK, method_label
from app.gui.scan_source import DEFAULT_MATERIAL, scan_source
from app.scan_runner import open_scan
from core import merl, plans
from core.acquisition.calibration.files import RigCalibration
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.scan import Binned
from core.acquisition.session import Session
from core.brdf import TabulatedBrdf
from core.grid import Grid
from core.materials.models.registry import parse_spec
from core.plans import ARM_ANGLES
from core.reconstruction.reconstruct import sample
from core.tabulate import tabulate
from devices.clock import FakeClock
from devices.config import is_simulated, load_rig

from .demo_scan import DemoScan
from .sim_plan import tiny_plan

SMALL = Grid(16, 16, 32)
WAIT_MS = 15000  # generous for slow CI; waits end as soon as the condition holds


@pytest.fixture(scope="module")
def gold():
    """A small specular table: enough structure for slices, fast to make."""
    return tabulate(parse_spec("ggx(roughness=0.2,fresnel=gold)").eval, SMALL, name="gold")


def connect(qtbot, w: MainWindow) -> None:
    rig = w.pages["rig"]
    rig.connect_button.click()
    qtbot.waitUntil(lambda: w.state.rig is not None, timeout=WAIT_MS)
    panel = rig.panels["turntable"]
    qtbot.waitUntil(lambda: "turntable: 0.00 deg" in panel.status.text(), timeout=WAIT_MS)


def test_every_page_constructs_and_shows(window, qtbot):
    for key, page in window.pages.items():
        window.show_page(key)
        qtbot.waitUntil(page.isVisible, timeout=WAIT_MS)
        assert page.header.text(), f"{key} page says nothing"
    assert window.estop.isVisible() and "EMERGENCY" in window.estop.text()
    assert window.steps.count() == 6


def test_connecting_the_sim_rig_and_moving_the_turntable_updates_the_status(window, qtbot):
    connect(qtbot, window)
    panel = window.pages["rig"].panels["turntable"]
    assert window.pages["rig"].header_state == "done"
    panel.target.setValue(4.0)
    panel.move.click()
    qtbot.waitUntil(lambda: "4.00 deg" in panel.status.text(), timeout=WAIT_MS)
    qtbot.waitUntil(lambda: not window.pool.busy("move-turntable"), timeout=WAIT_MS)
    # The message arrives through the GUI thread's queue, maybe after the worker is done.
    qtbot.waitUntil(
        lambda: any("move-turntable: done at 4" in t for t in window.pages["rig"].messages.texts()),
        timeout=WAIT_MS,
    )
    qtbot.waitUntil(lambda: "idle" in panel.status.text(), timeout=WAIT_MS)
    panel.step.setValue(1.0)
    panel.minus.click()
    qtbot.waitUntil(lambda: "3.00 deg" in panel.status.text(), timeout=WAIT_MS)


def test_emergency_stop_stops_a_running_move_while_another_worker_is_busy(window, qtbot):
    connect(qtbot, window)
    panel = window.pages["rig"].panels["turntable"]
    release = threading.Event()
    busy = window.pool.start(lambda: release.wait(20), name="busy")  # hogs nothing but a thread
    try:
        panel.move_to(150.0)
        qtbot.waitUntil(lambda: panel.last.get("moving", False), timeout=WAIT_MS)
        window.estop.click()
        qtbot.waitUntil(lambda: not window.pool.busy("move-turntable"), timeout=WAIT_MS)
        rig = window.state.rig
        qtbot.waitUntil(lambda: not rig.status()["turntable"]["moving"], timeout=WAIT_MS)
        assert rig.status()["turntable"]["position"] < 100.0
        qtbot.waitUntil(lambda: "EMERGENCY STOP" in window.estop_state.text(), timeout=WAIT_MS)
        assert "FAILED" not in window.estop_state.text()
        assert busy.is_alive()  # the stop did not wait for the busy worker
    finally:
        release.set()


def test_the_window_stays_responsive_during_a_long_worker(window, qtbot):
    ticks = []
    timer = QTimer()
    timer.setInterval(20)
    timer.timeout.connect(lambda: ticks.append(time.monotonic()))
    timer.start()

    def long_job(worker):
        end = time.monotonic() + 1.5
        x = np.zeros(200_000)
        while time.monotonic() < end:
            x = np.sin(x + 1.0)  # real work, holding and releasing the GIL like numpy does
            worker.check()
        return float(x[0])

    started = time.monotonic()
    w = window.pool.start(long_job, name="long")
    qtbot.waitUntil(lambda: w.done, timeout=WAIT_MS)
    ended = time.monotonic()
    timer.stop()
    during = [t for t in ticks if started < t < ended]
    assert len(during) >= 20, (
        f"only {len(during)} ticks of the GUI timer in {ended - started:.1f} s"
    )
    gaps = np.diff(during)
    assert gaps.max() < 0.5, f"the GUI froze for {gaps.max():.2f} s"


def test_a_worker_error_reaches_the_operator(window, qtbot):
    page = window.pages["reconstruct"]
    page.source.setCurrentText("a MERL .binary file")
    page.file.setText("/nonexistent/x.binary")
    page.run()
    qtbot.waitUntil(lambda: page.header_state == "error", timeout=WAIT_MS)
    assert "no such file" in page.header.text()
    assert any("no such file" in t for t in page.messages.texts())


def test_plan_page_lists_dense_and_our_method(window, qtbot, tmp_path):
    folder = tmp_path / "plans"
    folder.mkdir()
    rng = np.random.default_rng(1)
    ours = plans.Plan("few", "fewshot", SMALL, rng.choice(SMALL.size, 300, replace=False))
    ours.save(folder / "few.npz")
    page = window.pages["plan"]
    page.refresh()
    assert page.keys()[:2] == [QUICK, DENSE]  # the built-in plans, then the folder's
    assert "Our few-sample method" in page.header.text()
    assert method_label("fewshot").startswith("Our few-sample method")
    page.select(str(folder / "few.npz"))
    qtbot.waitUntil(lambda: window.state.plan is not None, timeout=WAIT_MS)
    assert window.state.plan.name == "few"
    assert page.bar_item is not None and page.coverage.has_image
    assert page.stats["per_theta_h"].sum() == np.unique(ours.bins).size


def test_demo_scan_fills_bins_and_previews_them(window, qtbot, gold):
    plan = plans.dense(SMALL)
    window.state.set_plan(plan)
    page = window.show_page("scan")
    assert "DEMO" not in page.source_label.text()  # the real scan is in this build
    demo = DemoScan(plan, gold, noise=0.0, pace_s=0.0)
    assert "DEMO" in demo.label
    page.start_source(demo)
    qtbot.waitUntil(lambda: page.worker.done, timeout=WAIT_MS)
    assert page.header_state == "done", page.header.text()
    assert page.filled == plan.bins.size
    qtbot.waitUntil(lambda: page.previews >= 1 and page.sphere.has_image, timeout=WAIT_MS)
    assert window.state.measured is not None
    got = window.state.measured.values[:, SMALL.valid]
    assert np.allclose(got, gold.values[:, SMALL.valid])


def test_scan_pause_resume_abort(window, qtbot, gold):
    plan = plans.dense(SMALL)
    window.state.set_plan(plan)
    page = window.show_page("scan")
    worker = page.start_source(DemoScan(plan, gold, pace_s=0.05))
    qtbot.waitUntil(lambda: page.filled > 0, timeout=WAIT_MS)
    page.pause()
    assert worker.paused and page.resume_button.isEnabled()
    page.resume()
    assert not worker.paused
    page.abort()
    qtbot.waitUntil(lambda: worker.done, timeout=WAIT_MS)
    assert page.header_state == "error" and "aborted" in page.header.text()
    assert 0 < page.filled < plan.bins.size
    assert page.start_button.isEnabled()


def test_reconstruct_a_small_table_with_pullpush(window, qtbot, gold):
    rng = np.random.default_rng(2)
    valid = np.flatnonzero(SMALL.valid.ravel())
    plan = plans.Plan("half", "test", SMALL, rng.choice(valid, valid.size // 2, replace=False))
    window.state.set_plan(plan)
    window.state.set_measured(sample(gold, plan))
    page = window.show_page("reconstruct")
    page.method.setCurrentText("pullpush")
    page.set_reference(gold)
    page.run_button.click()
    qtbot.waitUntil(lambda: page.result is not None, timeout=WAIT_MS)
    assert page.header_state == "done"
    assert page.sphere.has_image and page.slice.has_image and page.polar.has_image
    assert "relative RMS" in page.metrics.text()
    result = window.state.reconstruction
    assert np.all(np.isfinite(result.values[:, SMALL.valid]))


def test_export_writes_merl_binary_and_previews(window, qtbot, gold, tmp_path):
    window.state.set_reconstruction(gold)
    page = window.show_page("export")
    page.export_binary(tmp_path / "out.binary")
    qtbot.waitUntil(lambda: page.header_state == "done", timeout=WAIT_MS)
    back = merl.load(tmp_path / "out.binary")
    assert np.allclose(back.values[:, SMALL.valid], gold.values[:, SMALL.valid])
    page.export_previews(tmp_path)
    qtbot.waitUntil(lambda: (tmp_path / "gold-polar.png").is_file(), timeout=WAIT_MS)
    assert (tmp_path / "gold-sphere.png").is_file() and (tmp_path / "gold-slice.png").is_file()


def test_sessions_are_remembered_and_about_does_not_block(window, tmp_path):
    session = tmp_path / "session"
    session.mkdir()
    (session / "session.json").write_text('{"state": "interrupted"}')
    assert window.open_session(session)
    assert window.state.session == session
    assert window.settings.value("lastSession") == str(session)
    assert [a.text() for a in window.recent_menu.actions()] == [str(session)]
    assert not window.open_session(tmp_path / "missing")
    box = window.show_about()
    assert "CC BY-SA 4.0" in box.text() and "MIT" in box.text()
    box.close()


def test_closing_the_window_joins_every_thread(qtbot, tmp_path):
    settings = QSettings(str(tmp_path / "gui.ini"), QSettings.Format.IniFormat)
    w = MainWindow(rig="sim-small", settings=settings, plan_folder=str(tmp_path))
    qtbot.addWidget(w)
    w.show()
    before = set(threading.enumerate())
    connect(qtbot, w)
    w.pages["rig"].panels["turntable"].move_to(100.0)
    sleeper = w.pool.start(lambda worker: worker.sleep(60), name="sleeper")
    assert sleeper.is_alive()
    w.close()
    left = [t.name for t in threading.enumerate() if t not in before and t.is_alive()]
    assert not left, left
    assert w.state.rig is None
    # Geometry is remembered for the next window.
    assert QSettings(str(tmp_path / "gui.ini"), QSettings.Format.IniFormat).value("geometry")


SCAN_WAIT_MS = 90000  # a real (tiny) scan: a few seconds here, generous for slow CI


@pytest.fixture(scope="module")
def plan_tiny():
    return tiny_plan()


def nominal_calibration() -> RigCalibration:
    """The sim rig's nominal geometry as a calibration (relative values, scale 1).

    Given to the scans here so the runner does not photograph a calibration before each
    one (seconds per test); the Calibrate page's tests run the real procedure.
    """
    geometry = load_rig("sim-small").geometry
    cam, bench = geometry.camera, geometry.bench()
    return RigCalibration(
        intrinsics=(cam.fx, cam.fy, cam.cx, cam.cy),
        sphere_centre_mm=tuple(bench.sphere.centre),
        sphere_radius_mm=bench.sphere.radius,
        radiometry=RadiometricScale(np.ones(3), residuals={"uncalibrated": True}),
        residuals={"uncalibrated": True},
        rig="sim-small",
    )


def test_a_real_scan_through_the_scan_page_fills_bins_and_finishes(
    window, qtbot, tmp_path, plan_tiny
):
    window.state.set_plan(plan_tiny)
    page = window.show_page("scan")
    assert (
        "core.acquisition.scan" in page.source_label.text()
        and "DEMO" not in page.source_label.text()
    )
    folder = tmp_path / "session"
    src = scan_source(
        plan_tiny,
        rig="sim-small",
        session=folder,
        clock=FakeClock(),
        calibration=nominal_calibration(),
    )
    worker = page.start_source(src)
    qtbot.waitUntil(lambda: page.filled > 0, timeout=SCAN_WAIT_MS)  # bins fill while it runs
    qtbot.waitUntil(lambda: worker.done, timeout=SCAN_WAIT_MS)
    assert page.header_state == "done", page.header.text()
    # Every bin the photos saw fills, the plan's among them.
    with np.load(folder / "bins.npz", allow_pickle=False) as z:
        n_bins = int(z["bins"].size)
    assert n_bins > np.unique(plan_tiny.bins).size
    assert page.filled == n_bins and page.progress.value() == page.progress.maximum() == 5
    assert "151 of the plan's 151 bins measured" in page.log.toPlainText()
    qtbot.waitUntil(lambda: page.previews >= 1 and page.sphere.has_image, timeout=WAIT_MS)
    measured = window.state.measured
    assert np.count_nonzero(np.any(np.isfinite(measured.values), axis=0)) == n_bins
    assert Session.open(folder).state == "finished" and window.state.session == folder
    # The current HDR frame: one per arm angle, the last one the journal's last EXR.
    assert page.frames == 5 and page.frame.has_image
    last = Session.open(folder).journal()[-1]["hdr"]
    assert Path(last).name in page.frame.title.text()
    frame = page.frame.item.image
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.max() > 200


def scan_on_disk(plan, folder, *, stop_after_angles=None):
    """A session measured with the runner (no GUI); optionally paused after some angles."""
    with open_scan(
        "sim-small", plan, folder, clock=FakeClock(), calibration=nominal_calibration()
    ) as run:
        binned = 0
        for ev in run:
            binned += isinstance(ev, Binned)
            if stop_after_angles is not None and binned >= stop_after_angles:
                break
    return folder


def test_reopening_a_session_and_reconstructing_it(window, qtbot, tmp_path, plan_tiny):
    folder = scan_on_disk(plan_tiny, tmp_path / "s")
    assert window.open_session(folder)
    qtbot.waitUntil(lambda: window.loaded_session is not None, timeout=WAIT_MS)
    assert window.state.plan.name == "tiny" and window.state.measured is not None
    page = window.pages["reconstruct"]
    qtbot.waitUntil(page.isVisible, timeout=WAIT_MS)  # a finished session opens there
    # Every bin the photos saw, the plan's 151 among them.
    with np.load(folder / "bins.npz", allow_pickle=False) as z:
        n_bins = int(z["bins"].size)
    assert n_bins > 5 * 151 and f"measured {n_bins:,} bins" in page.header.text()
    page.method.setCurrentText("pullpush")
    page.run_button.click()
    qtbot.waitUntil(lambda: page.result is not None, timeout=WAIT_MS)
    assert page.header_state == "done", page.header.text()
    assert np.all(np.isfinite(window.state.reconstruction.values[:, SMALL.valid]))
    # Kept in the session with what made it, as `brdflab reconstruct` keeps it.
    kept = folder / "reconstructions" / "pullpush.binary"
    made = json.loads(kept.with_suffix(".json").read_text())
    assert "Kept in the session as pullpush.binary" in page.header.text()
    assert made["method"] == "pullpush" and made["measured_bins"] == n_bins
    assert made["sha256"] == hashlib.sha256(kept.read_bytes()).hexdigest()
    assert kept.read_bytes() == merl.encode(window.state.reconstruction)
    # A table that is not the session's (running means after an abort, another file) is
    # reconstructed but not kept there under the session's name.
    kept.unlink()
    window.state.set_measured(TabulatedBrdf(window.state.measured.values.copy(), name="other"))
    before = page.result
    # The first run ends (its worker done, the button enabled again) before the second starts.
    qtbot.waitUntil(lambda: page.worker.done and page.run_button.isEnabled(), timeout=WAIT_MS)
    page.run_button.click()
    qtbot.waitUntil(lambda: page.result is not before, timeout=WAIT_MS)
    assert page.header_state == "done" and "Kept in the session" not in page.header.text()
    assert not kept.exists()


def test_reopening_a_paused_session_offers_resume_and_finishes_it(
    window, qtbot, tmp_path, plan_tiny
):
    folder = scan_on_disk(plan_tiny, tmp_path / "s", stop_after_angles=2)
    assert Session.open(folder).state == "paused"
    window.open_session(folder)
    qtbot.waitUntil(lambda: window.resume_box is not None, timeout=WAIT_MS)
    assert "2 of 5" in window.resume_box.text()
    window.resume_box.close()
    worker = window.resume_session(clock=FakeClock())
    page = window.pages["scan"]
    qtbot.waitUntil(lambda: worker.done, timeout=SCAN_WAIT_MS)
    assert page.header_state == "done", page.header.text()
    with np.load(folder / "bins.npz", allow_pickle=False) as z:
        assert page.filled == z["bins"].size > np.unique(plan_tiny.bins).size
    assert Session.open(folder).state == "finished"
    assert len(Session.open(folder).journal()) == 5


def test_abort_while_the_scan_plans_its_arm_angles_ends_it_there(
    window, qtbot, tmp_path, plan_tiny
):
    # Planning is one long plain call inside the setup; its progress is where an abort lands.
    window.state.set_plan(plan_tiny)
    page = window.show_page("scan")
    folder = tmp_path / "session"
    src = scan_source(
        plan_tiny,
        rig="sim-small",
        session=folder,
        clock=FakeClock(),
        calibration=nominal_calibration(),
    )
    lines = []

    def on_event(ev):
        lines.append(ev.message)
        if ev.message.startswith("planning arm angles: "):
            page.abort()

    worker = page.start_source(src)
    worker.yielded.connect(on_event)
    qtbot.waitUntil(lambda: worker.done, timeout=SCAN_WAIT_MS)
    assert worker.aborted and page.header_state == "error" and "aborted" in page.header.text()
    planned = [line for line in lines if line.startswith("planning arm angles: ")]
    done, total = map(int, planned[-1].split(": ")[1].split("/"))
    assert done < total  # it stopped part-way, not after planning
    assert list(tmp_path.iterdir()) == []  # no session, no staging


def test_the_scan_page_names_a_material_for_a_simulated_camera_only(window, tmp_path):
    page = window.pages["scan"]
    assert window.state.rig is None and is_simulated(window.state.rig_source)
    page.material.setText("")
    assert page._material() == DEFAULT_MATERIAL  # the sim rig's default sample
    window.state.rig_source = str(tmp_path / "lab.toml")  # a rig with a real camera
    page.material.setText("ggx(roughness=0.1)")
    assert page._material() is None  # the runner would refuse a material for it


def test_plan_page_lists_photo_plans_first_with_their_predicted_error(window, tmp_path):
    folder = tmp_path / "plans"
    folder.mkdir()
    rng = np.random.default_rng(2)
    bins = rng.choice(SMALL.size, 200, replace=False)
    plans.Plan("cwb", "cwb", SMALL, bins).save(folder / "cwb.npz")
    for k, err in ((20, 0.051), (3, 0.083)):
        plans.Plan(
            f"photos-{k}",
            "footprint-fit",
            SMALL,
            bins,
            data={ARM_ANGLES: np.linspace(20, 150, k)},
            meta={
                "kind": "photos",
                "rig": "sim",
                "predicted": {"cosine_weighted_rms": {"median": err}},
            },
        ).save(folder / f"photos-{k}.npz")
    page = window.pages["plan"]
    page.refresh()
    keys = page.keys()
    assert keys[2:] == [str(folder / f) for f in ("photos-3.npz", "photos-20.npz", "cwb.npz")]
    assert page.list.item(2).text() == (
        "photos-3 — 3 photos on rig sim, predicted error 8.3 % (cosine-weighted)"
    )
