"""The GUI's self-demonstration (``brdflab gui --demo``) and the emergency stop of a scan
that connected its own rig."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PySide6.QtCore import QSettings
from PySide6.QtGui import QImage

from app.cli.main import main as cli_main
from app.gui.demo import PAGES, DemoError, demo_plan, run_demo
from app.gui.main_window import MainWindow
from app.gui.scan_source import scan_source
from core import merl
from core.acquisition.hdr import read_exr
from core.acquisition.session import Session
from core.brdf import TabulatedBrdf
from core.grid import Grid
from devices.clock import FakeClock

from .test_gui import nominal_calibration

WAIT_MS = 60000
SMALL_VALID = Grid(16, 16, 32).valid


def image_is_a_screenshot(path) -> None:
    img = QImage(str(path))
    assert not img.isNull(), f"{path} is not an image"
    assert img.width() >= 800 and img.height() >= 500, (path, img.width(), img.height())
    img = img.convertToFormat(QImage.Format.Format_RGB32)
    px = np.frombuffer(img.constBits(), dtype=np.uint32, count=img.width() * img.height())
    assert np.unique(px).size > 50, f"{path} is nearly one colour"


def test_the_demo_drives_every_page_and_exports_into_the_session(qapp, qtbot, tmp_path, capsys):
    shots, session = tmp_path / "shots", tmp_path / "session"
    argv = [
        "gui",
        "--demo",
        "--rig",
        "sim-small",
        "--screenshots",
        str(shots),
        "--session",
        str(session),
    ]
    assert cli_main(argv) == 0
    out = capsys.readouterr().out
    assert "demo finished: 6 screenshots" in out
    for page in PAGES:
        image_is_a_screenshot(shots / f"gui-{page}.png")
    out_dir = session / "reconstructions"
    # The reconstruction kept with its provenance (as `brdflab reconstruct` keeps it), and the
    # export's MERL file beside its EXRs, previews and report.
    kept = out_dir / "pullpush.binary"
    assert kept.is_file() and kept.with_suffix(".json").is_file()
    binaries = [p for p in out_dir.glob("*.binary") if p != kept]
    assert len(binaries) == 1 and str(binaries[0]) in out
    assert binaries[0].read_bytes() == kept.read_bytes()
    table = merl.load(binaries[0])
    assert np.all(np.isfinite(table.values[:, table.grid.valid]))
    # EXR slices and the report, through the Export page's widgets.
    stem = binaries[0].stem
    exrs = sorted(out_dir.glob(f"{stem}*.exr"))
    assert len(exrs) >= 4
    radiance, _meta = read_exr(exrs[0])
    assert radiance.shape[:2] == table.values.shape[1:3]
    report = (out_dir / f"{stem}-report.html").read_text()
    assert "relative" in report.lower()  # scored against the demo's reference
    opened = Session.open(session)
    assert opened.state == "finished"
    # The calibration the demo ran and accepted on the Calibrate page is the session's: the
    # scan did not calibrate again (no calibration photographs in the session).
    cal = opened.rig_calibration
    assert cal is not None and cal.rig == "sim-small" and "outline_px" in cal.residuals
    assert not [p.name for p in (session / "raw").iterdir() if not p.name.startswith("a")]
    # The session is finished now: the demo will not scan into it again (one line, exit 2).
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not empty" in err[0]
    reopen_and_reconstruct_with_pca(qtbot, tmp_path, session, truth=_reference(table.grid))


def _reference(grid):
    from app.gui.scan_source import DEFAULT_MATERIAL
    from core.materials.models.registry import parse_spec
    from core.tabulate import tabulate

    return tabulate(parse_spec(DEFAULT_MATERIAL).eval, grid, name="truth")


def reopen_and_reconstruct_with_pca(qtbot, tmp_path, session, *, truth) -> None:
    """The operator's next day: File → Open Session, then File → Recent in a new window,
    a second method (pca, with a corpus built from the Reconstruct page), the metrics."""
    settings = QSettings(str(tmp_path / "operator.ini"), QSettings.Format.IniFormat)
    first = MainWindow(rig="sim-small", settings=settings, plan_folder=str(tmp_path / "plans"))
    qtbot.addWidget(first)
    first.open_session(session)  # what File → Open Session… does with the chosen folder
    qtbot.waitUntil(lambda: first.loaded_session is not None, timeout=WAIT_MS)
    first.close()
    w = MainWindow(rig="sim-small", settings=settings, plan_folder=str(tmp_path / "plans"))
    qtbot.addWidget(w)
    w.show()
    try:
        recent = w.recent_menu.actions()
        assert [a.text() for a in recent] == [str(session)]
        recent[0].trigger()
        page = w.pages["reconstruct"]
        qtbot.waitUntil(page.isVisible, timeout=WAIT_MS)  # a finished session opens there
        assert w.state.measured is not None and "measured" in page.header.text()
        page.corpus_source = "synthetic"
        page.corpus_root = tmp_path / "corpora"
        page.method.setCurrentText("pca")
        page.corpus_build.click()
        qtbot.waitUntil(lambda: bool(page.corpus.text()), timeout=WAIT_MS)
        page.truth_button.click()  # the simulated sample, tabulated, as the reference
        qtbot.waitUntil(lambda: page.reference is not None, timeout=WAIT_MS)
        assert page.reference.name.startswith("simulated ggx")
        page.run_button.click()
        qtbot.waitUntil(lambda: page.result is not None, timeout=WAIT_MS)
        assert page.header_state == "done", page.header.text()
        assert page.result["result"].meta["method"] == "pca"
        m = page.result["metrics"]
        # Scored over every valid bin; the quick plan is no pca plan, so the error is large
        # (see the report: 0.9 with the Neural-BRDF corpus, 3.9 with the synthetic one).
        assert m["bins"] > 1000 and np.isfinite(m["relative_rms"])
        assert np.all(np.isfinite(w.state.reconstruction.values[:, SMALL_VALID]))
        assert "relative RMS" in page.metrics.text()
    finally:
        w.close()


def test_the_demo_refuses_what_it_cannot_do(qapp, tmp_path, capsys):
    assert cli_main(["gui", "--demo", "--session", str(tmp_path / "x")]) == 2
    assert cli_main(["gui", "--screenshots", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 2
    with pytest.raises(DemoError, match="simulated rig only"):
        run_demo(rig="some.toml", screenshots=tmp_path, session=tmp_path / "y")
    with pytest.raises(DemoError, match="timed out"):
        run_demo(screenshots=tmp_path / "shots", session=tmp_path / "z", timeout_s=0.01)


def test_emergency_stop_stops_the_rig_a_scan_connected_itself(qtbot, tmp_path):
    settings = QSettings(str(tmp_path / "gui.ini"), QSettings.Format.IniFormat)
    w = MainWindow(rig="sim-small", settings=settings, plan_folder=str(tmp_path / "plans"))
    qtbot.addWidget(w)
    w.show()
    try:
        plan = demo_plan()
        w.state.set_plan(plan)
        page = w.show_page("scan")
        src = scan_source(
            plan,
            rig="sim-small",
            session=tmp_path / "s",
            clock=FakeClock(),
            calibration=nominal_calibration(),
        )
        stops = []
        real_stop, real_events = src.stop, src.events
        src.stop = lambda: (stops.append(True), real_stop())

        def events(worker):  # parks after the first arm angle, its own rig connected
            for ev in real_events(worker):
                yield ev
                if ev.kind == "binned":
                    worker.pause()

        src.events = events
        worker = page.start_source(src)
        qtbot.waitUntil(lambda: page.filled > 0 and worker.paused, timeout=WAIT_MS)
        assert w.state.rig is None and page.own_rig_stop() is not None
        w.estop.click()
        qtbot.waitUntil(lambda: bool(stops), timeout=WAIT_MS)
        qtbot.waitUntil(lambda: worker.done, timeout=WAIT_MS)
        assert worker.aborted
        qtbot.waitUntil(lambda: "EMERGENCY STOP" in w.estop_state.text(), timeout=WAIT_MS)
        assert "FAILED" not in w.estop_state.text()
        assert page.own_rig_stop() is None  # nothing running any more
    finally:
        w.close()


def test_the_demo_measures_with_a_photo_plan_of_a_plan_folder(qapp, tmp_path, capsys):
    """``--plans P --plan photos-2 --corpus C --material F``: the Plan page's list, the photo
    plan, the material photographed, the plan's method with the corpus, scored against it."""
    from core.materials import corpus as corpus_mod
    from core.metrics import cosine_weighted_rms
    from core.planning.build import build_photo_plans
    from devices.config import load_rig

    grid = Grid(16, 16, 32)
    full = corpus_mod.build("synthetic:8", tmp_path / "full", grid=grid)
    name = full.names[3]
    corpus = corpus_mod.build("synthetic:8", tmp_path / "corpus", grid=grid, exclude=name)
    material = tmp_path / "sample.binary"
    merl.save(full.brdf(name), material)
    config = load_rig("sim-small")
    t = config.geometry.limits["turntable"]
    made = build_photo_plans(
        corpus,
        config.geometry.bench(),
        [2],
        rig="sim-small",
        limits_deg=(t.low, t.high),
        step_deg=15.0,
        loo_materials=4,
        predict_materials=4,
        compare_spread=False,
        choose_fit=False,
        corpus_meta={"corpus_identity": corpus.identity},
    )
    plans_dir = tmp_path / "plans"
    plans_dir.mkdir()
    made[2].to_plan().save(plans_dir / "photos-2.npz")
    shots, session = tmp_path / "shots", tmp_path / "session"
    base = ["gui", "--demo", "--rig", "sim-small", "--screenshots", str(shots)]
    measure = [
        "--plans",
        str(plans_dir),
        "--plan",
        "photos-2",
        "--corpus",
        str(tmp_path / "corpus"),
    ]
    # Half the options: one line naming what is missing.
    assert cli_main([*base, "--session", str(tmp_path / "s1"), *measure]) == 2
    assert "--material" in capsys.readouterr().err
    assert cli_main([*base, "--session", str(session), *measure, "--material", str(material)]) == 0
    assert "demo finished: 6 screenshots" in capsys.readouterr().out
    opened = Session.open(session)
    assert opened.state == "finished" and opened.plan.name == "photos-2"
    assert len(opened.angles_deg) == 2
    kept = session / "reconstructions" / "footprint-fit.binary"
    assert kept.is_file()
    made_by = json.loads(kept.with_suffix(".json").read_text())
    assert made_by["method"] == "footprint-fit" and made_by["corpus_identity"] == corpus.identity
    # What the two photos measured beats the corpus's mean, the prior without them.
    estimate, truth = merl.load(kept), full.brdf(name)
    prior = TabulatedBrdf(np.mean(corpus.values, axis=0), name="corpus mean")
    assert cosine_weighted_rms(estimate, truth) < 0.7 * cosine_weighted_rms(prior, truth)
    assert cli_main(["gui", "--plans", str(plans_dir)]) == 2
    assert "goes with --demo" in capsys.readouterr().err


def test_a_filling_tables_preview_shows_each_bin_its_nearest_slice_in_theta_d():
    from app.gui.images import along_theta_d, sphere_rgb8

    grid = Grid(16, 16, 32)
    values = np.full((3, *grid.shape), np.nan)
    values[:, :, 5] = 0.1  # one photo's slice
    values[:, :, 11] = 0.3  # another's
    filled = along_theta_d(values)
    assert np.all(filled[:, :, :5] == 0.1)  # below the first slice: the one above
    assert np.all(filled[:, :, 5:11] == 0.1) and np.all(filled[:, :, 11:] == 0.3)
    partial = sphere_rgb8(TabulatedBrdf(values), size=64, partial=True)
    bare = TabulatedBrdf(values)
    from core.output import preview

    black = preview.to_srgb8(preview.sphere(bare, size=64, interpolation="nearest"))
    assert np.count_nonzero(partial.sum(axis=2)) > 3 * np.count_nonzero(black.sum(axis=2))
