"""Sessions on disk and the scan generator: crash safety, resume, bad folders, the table."""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import pytest

from core import plans
from core.acquisition import scan as scan_mod
from core.acquisition import session as session_mod
from core.acquisition.bench import Bench
from core.acquisition.binning import Samples, SphereGeometry, brdf_samples, trimmed_mean
from core.acquisition.calibration.files import RigCalibration
from core.acquisition.calibration.procedure import white_reference
from core.acquisition.hdr import read_exr
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.rebin import rebin
from core.acquisition.scan import Binned, Captured, Moved, Skipped, scan
from core.acquisition.session import Session, bench_from_dict, bench_to_dict, measured_table
from core.errors import BrdflabError, FormatError
from core.grid import Grid
from core.progress import Progress
from devices.errors import DeviceError

from .scan_rig import EXPOSURES, binned, sim_bench, sim_devices

GRID = Grid(16, 16, 32)
ANGLES = (25.0, 45.0, 70.0, 100.0)


def new_session(folder, *, angles=ANGLES, plan=None):
    return Session.create(
        folder,
        bench=sim_bench(),
        plan=plan or plans.dense(GRID),
        angles_deg=angles,
        exposures_s=EXPOSURES,
        calibration=RadiometricScale(np.ones(3)),
        material={"name": "gold ggx"},
    )


def run_scan(devices, session, *, stop_after=None):
    """Iterate a scan; stop (like a pause or a kill) after the ``stop_after``-th event."""
    events = []
    gen = scan(
        devices,
        session.bench,
        session.plan,
        session,
        calibration=session.calibration,
        exposures=session.exposures_s,
    )
    for ev in gen:
        events.append(ev)
        # The journal never names a file that is not on disk, at any point.
        Session.open(session.folder).journal()
        if stop_after is not None and len(events) >= stop_after:
            gen.close()
            break
    return events


def test_bench_round_trips_through_plain_data():
    b = sim_bench()
    back = bench_from_dict(json.loads(json.dumps(bench_to_dict(b))))
    np.testing.assert_allclose(back.camera.matrix, b.camera.matrix)
    np.testing.assert_allclose(back.arm.light_position(33.0), b.arm.light_position(33.0))
    assert back.sphere.radius == b.sphere.radius
    # the light's size travels too; a session written before it had one reads as a point
    wide = Bench(b.camera, b.sphere, dataclasses.replace(b.arm, diameter=6.0))
    data = bench_to_dict(wide)
    assert bench_from_dict(json.loads(json.dumps(data))).arm.diameter == 6.0
    del data["arm"]["diameter"]
    assert bench_from_dict(data).arm.diameter == 0.0


def test_create_and_open(tmp_path):
    s = new_session(tmp_path / "s")
    again = Session.open(tmp_path / "s")
    assert again.state == "created" and again.angles_deg == list(ANGLES)
    assert again.plan.grid == GRID and again.calibration.scale.tolist() == [1, 1, 1]
    assert {p.name for p in s.folder.iterdir()} >= {"session.json", "plan.npz", "journal.jsonl"}
    with pytest.raises(BrdflabError, match="not an empty folder"):
        new_session(tmp_path / "s")


def test_hand_edited_or_foreign_session_files_are_clear_errors(tmp_path):
    s = new_session(tmp_path / "s")
    path = s.folder / "session.json"
    text = path.read_text()
    path.write_text(text.replace('"state": "created",', '"state": "created"'))
    with pytest.raises(FormatError, match=r"session\.json: not valid JSON \(line \d+"):
        Session.open(s.folder)
    info = json.loads(text)
    path.write_text(json.dumps({**info, "schema": 99}))
    with pytest.raises(FormatError, match="schema 99"):
        Session.open(s.folder)
    path.write_text(json.dumps({**info, "bench": {"camera": {}}}))
    with pytest.raises(FormatError, match="bad bench geometry"):
        Session.open(s.folder)
    with pytest.raises(FormatError, match=r"no session\.json"):
        Session.open(tmp_path)


def test_journal_paths_must_stay_inside_the_session(tmp_path):
    s = new_session(tmp_path / "s")
    (tmp_path / "outside.npz").write_bytes(b"x")
    (s.folder / "journal.jsonl").write_text(
        json.dumps({"index": 0, "samples": "../outside.npz"}) + "\n"
    )
    with pytest.raises(FormatError, match="outside the session"):
        s.journal()


def test_torn_last_journal_line_is_ignored_then_cut_off(tmp_path):
    s = new_session(tmp_path / "s")
    s.append_journal({"index": 0})
    with open(s.folder / "journal.jsonl", "ab") as f:
        f.write(b'{"index": 1, "sam')  # killed mid-append
    assert [e["index"] for e in s.journal()] == [0]
    s.append_journal({"index": 2})
    assert [e["index"] for e in s.journal()] == [0, 2]
    (s.folder / "journal.jsonl").write_text('{"index": 0}\nnot json\n{"index": 1}\n')
    with pytest.raises(FormatError, match="line 2"):
        s.journal()


def test_a_write_interrupted_midway_leaves_a_loadable_session(tmp_path, monkeypatch):
    s = new_session(tmp_path / "s")
    s.append_journal({"index": 0})

    def torn_write(path, *chunks):
        tmp = path.with_name(f".{path.name}.tmp-1")
        tmp.write_bytes(b"".join(chunks)[:10])
        raise OSError("disk pulled")

    monkeypatch.setattr(session_mod, "atomic_write", torn_write)
    with pytest.raises(OSError, match="disk pulled"):
        s.write_samples(1, Samples(np.arange(3), np.ones((3, 3), np.float32)), angle_deg=1.0)
    with pytest.raises(OSError, match="disk pulled"):
        s.update(state="scanning")
    monkeypatch.undo()
    again = Session.open(s.folder)
    assert again.state == "created"  # the old session.json, whole
    assert [e["index"] for e in again.journal()] == [0]
    assert not (s.folder / "samples" / "a0001.npz").exists()
    with pytest.raises(BrdflabError, match="missing"):
        again.append_journal({"index": 1, "samples": "samples/a0001.npz"})


def test_scan_yields_events_and_writes_the_session(tmp_path):
    s = new_session(tmp_path / "s")
    with sim_devices() as dev:
        events = run_scan(dev, s)
    kinds = [type(e).__name__ for e in events]
    assert kinds[:4] == ["Moved", "Captured", "Binned", "Progress"] and len(events) == 16
    moved = [e for e in events if isinstance(e, Moved)]
    assert [round(e.actual_deg, 1) for e in moved] == list(ANGLES)
    assert all(len(e.frames) == len(EXPOSURES) for e in events if isinstance(e, Captured))
    last = events[-1]
    assert isinstance(last, Progress) and (last.done, last.total, last.eta_s) == (4, 4, 0.0)
    again = Session.open(s.folder)
    assert again.state == "finished" and len(again.journal()) == 4
    for sub, n in (("raw", 4 * len(EXPOSURES)), ("hdr", 4), ("samples", 4)):
        assert len(list((s.folder / sub).iterdir())) == n
    with np.load(s.folder / "bins.npz", allow_pickle=False) as z:
        n_bins = z["bins"].size
        assert z["mean"].shape == (n_bins, 3) and n_bins > 200
    table = measured_table(again)
    assert table.values.shape == (3, *GRID.shape)
    measured = np.isfinite(table.values[1])
    assert measured.sum() == n_bins
    binned = [e for e in events if isinstance(e, Binned)][-1]
    np.testing.assert_array_equal(binned.accumulator.count[1].reshape(GRID.shape) > 0, measured)


def test_resume_after_a_stop_gives_the_same_bins(tmp_path):
    whole = new_session(tmp_path / "whole")
    with sim_devices() as dev:
        run_scan(dev, whole)
    parts = new_session(tmp_path / "parts")
    with sim_devices() as dev:
        first = run_scan(dev, parts, stop_after=6)  # mid-way through the second angle
    assert isinstance(first[-1], Captured)
    assert Session.open(parts.folder).state == "paused"
    assert len(Session.open(parts.folder).journal()) == 1
    with sim_devices() as dev:  # a fresh generator, fresh devices: a new process would be
        second = run_scan(dev, Session.open(parts.folder))
    assert [type(e) for e in second[:1]] == [Skipped]
    assert sum(isinstance(e, Moved) for e in second) == 3
    a, b = measured_table(Session.open(whole.folder)), measured_table(Session.open(parts.folder))
    np.testing.assert_array_equal(np.isfinite(a.values), np.isfinite(b.values))
    # Equal up to noise: the resumed camera draws other (tiny) sensor noise for the angles
    # it redoes, which moves a few sparsely sampled bins.
    m = np.isfinite(a.values)
    rel = np.abs(a.values[m] / b.values[m] - 1)
    assert np.mean(rel < 2e-3) > 0.99 and rel.max() < 0.05


class _Recording:
    """A turntable that records its moves (and can fail one), delegating to the real one."""

    def __init__(self, axis, log, *, fail_at=None):
        self.axis, self.log, self.fail_at = axis, log, fail_at

    def move_to(self, target, *, timeout=None):
        self.log.append(("move", target, time.perf_counter()))
        if self.fail_at is not None and target == self.fail_at:
            raise DeviceError("turntable: drive alarm (test)")
        return self.axis.move_to(target, timeout=timeout)

    def position(self):
        return self.axis.position()


def test_a_photo_is_processed_while_the_arm_moves_to_the_next(tmp_path, monkeypatch):
    log = []
    real = scan_mod._process

    def slow(job, *args):
        log.append(("start", job.index, time.perf_counter()))
        time.sleep(0.3)
        out = real(job, *args)
        log.append(("end", job.index, time.perf_counter()))
        return out

    monkeypatch.setattr(scan_mod, "_process", slow)
    s = new_session(tmp_path / "s", angles=(25.0, 45.0, 70.0))
    with sim_devices() as dev:
        dev = dataclasses.replace(dev, turntable=_Recording(dev.turntable, log))
        events = run_scan(dev, s)
    moves = [at for kind, target, at in log if kind == "move"]
    ends = {i: at for kind, i, at in log if kind == "end"}
    starts = {i: at for kind, i, at in log if kind == "start"}
    assert sorted(starts) == sorted(ends) == [0, 1, 2]
    assert len(moves) == 3  # each angle once: the one reached while processing is not re-moved
    # The move to the next angle starts before the photo's processing ends (it sleeps 0.3 s).
    assert moves[1] < ends[0] and moves[2] < ends[1]
    assert starts[1] > ends[0]  # one worker: photos are processed one after another
    # The events and the journal keep their order.
    kinds = [type(e).__name__ for e in events]
    assert kinds == ["Moved", "Captured", "Binned", "Progress"] * 3
    assert [e["index"] for e in Session.open(s.folder).journal()] == [0, 1, 2]


def test_a_move_that_fails_while_a_photo_is_processed_still_journals_it(tmp_path):
    s = new_session(tmp_path / "s", angles=(25.0, 45.0, 70.0))
    with sim_devices() as dev:
        dev = dataclasses.replace(dev, turntable=_Recording(dev.turntable, [], fail_at=45.0))
        with pytest.raises(DeviceError, match="drive alarm"):
            run_scan(dev, s)
    again = Session.open(s.folder)
    assert again.state == "paused" and [e["index"] for e in again.journal()] == [0]
    assert again.read_samples(again.journal()[0]).bins.size > 0
    with sim_devices() as dev:
        events = run_scan(dev, again)
    assert [type(e).__name__ for e in events][:2] == ["Skipped", "Moved"]
    assert [e["index"] for e in Session.open(s.folder).journal()] == [0, 1, 2]


def test_a_restricted_plan_still_measures_every_bin_its_photos_see(tmp_path):
    dense = plans.dense(GRID)
    plan = plans.Plan("some", "cwb", GRID, dense.bins[::5])
    s = new_session(tmp_path / "s", angles=(40.0,), plan=plan)
    with sim_devices() as dev:
        events = run_scan(dev, s)
    got = np.isfinite(measured_table(Session.open(s.folder)).values[1]).ravel()
    in_plan = plan.bin_mask().ravel()
    assert np.any(got & in_plan) and np.count_nonzero(got & ~in_plan) > 3 * np.count_nonzero(
        got & in_plan
    )
    # The plan's coverage is still what the scan reports, and what the runner sums up.
    binned = [e for e in events if isinstance(e, Binned)][-1]
    assert binned.plan_bins == np.unique(plan.bins).size
    assert binned.plan_measured == np.count_nonzero(
        np.isfinite(measured_table(Session.open(s.folder)).values).any(axis=0).ravel() & in_plan
    )
    # The plan changes nothing of what is measured: a dense scan of the same photo (the
    # quiet sensor, the same seed) gives the same trimmed means in every bin.
    d = new_session(tmp_path / "d", angles=(40.0,))
    with sim_devices() as dev:
        run_scan(dev, d)
    a, b = measured_table(Session.open(s.folder)), measured_table(Session.open(d.folder))
    np.testing.assert_array_equal(a.values, b.values)


def test_rebinning_a_restricted_plan_session_keeps_every_bin_too(tmp_path):
    dense = plans.dense(GRID)
    plan = plans.Plan("some", "cwb", GRID, dense.bins[::5])
    s = new_session(tmp_path / "s", angles=(40.0, 80.0), plan=plan)
    with sim_devices() as dev:
        run_scan(dev, s)
    b = s.bench
    same = RigCalibration(
        intrinsics=(b.camera.fx, b.camera.fy, b.camera.cx, b.camera.cy),
        sphere_centre_mm=tuple(b.sphere.centre),
        sphere_radius_mm=b.sphere.radius,
    )
    again = rebin(s, same, out=tmp_path / "again")
    got = np.isfinite(measured_table(again).values[1]).ravel()
    assert np.count_nonzero(got & ~plan.bin_mask().ravel()) > np.count_nonzero(got) // 2
    # The same geometry and scale: the same bins and trimmed means as the scan's.
    np.testing.assert_array_equal(measured_table(again).values, measured_table(s).values)


def test_plan_bins_keep_the_trimmed_means_a_plan_only_binning_gave(tmp_path):
    """Stored compactly, the plan bins' trimmed means are those of binning only the plan's
    bins (as the scan did before it kept every bin) to float16 rounding (2⁻¹¹)."""
    dense = plans.dense(GRID)
    plan = plans.Plan("some", "cwb", GRID, dense.bins[::5])
    s = new_session(tmp_path / "s", angles=(40.0, 80.0), plan=plan)
    with sim_devices() as dev:
        run_scan(dev, s)
    s = Session.open(s.folder)
    geometry = SphereGeometry(binned(s.bench), options=s.options)
    keep = plan.bin_mask().ravel()
    parts = []
    for entry in s.journal():
        radiance, _ = read_exr(s.folder / entry["hdr"])
        light = s.bench.arm.light_position(entry["actual_deg"])
        parts.append(brdf_samples(radiance, geometry, light, GRID, s.calibration, keep_bins=keep))
    bins = np.concatenate([p.bins for p in parts])
    values = np.concatenate([p.values for p in parts])
    before, count = trimmed_mean(bins, values, n_bins=GRID.size)
    now = measured_table(s).values.reshape(3, -1)
    planned = count > 0
    assert planned.any()
    np.testing.assert_allclose(now[planned], before[planned], rtol=2.0**-11, atol=0)
    _, count_now = trimmed_mean(*s.all_samples(), n_bins=GRID.size)
    np.testing.assert_array_equal(count_now[:, keep], count[:, keep])


def test_samples_files_are_compact_and_read_back_within_float16_rounding(tmp_path):
    s = new_session(tmp_path / "s")
    rng = np.random.default_rng(1)
    bins = rng.integers(0, GRID.size, 5000)
    values = rng.lognormal(0.0, 3.0, (5000, 3)).astype(np.float32) * np.float32(1e6)
    values[::97, 1] = np.nan  # saturated
    values[::101, 0] = -0.5  # a dark pixel's noise
    rel = s.write_samples(0, Samples(bins, values), angle_deg=10.0)
    with np.load(s.folder / rel, allow_pickle=False) as z:
        assert z["bins"].dtype == np.int32 and np.all(np.diff(z["bins"]) >= 0)
        assert z["values"].dtype == np.float16
    back = s.read_samples({"samples": rel})
    order = np.argsort(bins, kind="stable")
    np.testing.assert_array_equal(back.bins, bins[order])
    assert back.bins.dtype == np.int64 and back.values.dtype == np.float32
    want = values[order]
    np.testing.assert_array_equal(np.isnan(back.values), np.isnan(want))
    ok = np.isfinite(want) & (np.abs(want) > np.nanmax(np.abs(want)) * 2.0**-20)
    np.testing.assert_allclose(back.values[ok], want[ok], rtol=2.0**-11, atol=0)
    # Tiny and empty files too.
    for v in (np.full((3, 3), 1e-30, np.float32), np.zeros((3, 3), np.float32)):
        rel = s.write_samples(1, Samples(np.arange(3), v), angle_deg=1.0)
        np.testing.assert_allclose(s.read_samples({"samples": rel}).values, v, rtol=2.0**-11)
    rel = s.write_samples(2, Samples(np.zeros(0, np.int64), np.zeros((0, 3))), angle_deg=1.0)
    assert s.read_samples({"samples": rel}).bins.size == 0


def test_older_samples_files_still_read(tmp_path):
    """int64 bins in pixel order and float32 values, no scale: as sessions stored them before."""
    s = new_session(tmp_path / "s")
    bins = np.array([7, 3, 7, 1], np.int64)
    values = np.arange(12, dtype=np.float32).reshape(4, 3) * np.float32(1.1)
    np.savez_compressed(
        s.folder_of("samples") / "a0000.npz", bins=bins, values=values, angle_deg=np.float64(3.0)
    )
    back = s.read_samples({"samples": "samples/a0000.npz"})
    np.testing.assert_array_equal(back.bins, bins)
    np.testing.assert_array_equal(back.values, values)


def test_reference_calibration_on_the_simulated_rig(tmp_path):
    s = new_session(tmp_path / "s")
    with sim_devices() as dev:
        view = {"now": "sample"}
        dev.camera.link(view=lambda: view["now"])
        view["now"] = "reference"
        ref = white_reference(
            dev,
            s.bench,
            directory=s.folder,
            albedo=0.99,
            angle_deg=20.0,
            exposures=EXPOSURES,
            options=s.options,
        )
        cal = ref.scale
        s.set_calibration(cal)
    assert Session.open(s.folder).calibration.scale.tolist() == cal.scale.tolist()
    # The simulated camera's responsivity is the truth: k = responsivity·intensity.
    np.testing.assert_allclose(cal.scale, dev.camera.responsivity, rtol=0.01)
    assert (s.folder / "hdr" / "reference.exr").is_file()


# ---------------------------------------------------------------------------------------------
# The rig calibration in session.json


def rig_calibration(**changes):
    from core.acquisition.calibration.files import RigCalibration

    bench = sim_bench()
    fields = {
        "intrinsics": (8000.0, 8000.0, 159.5, 119.5),
        "sphere_centre_mm": bench.sphere.centre + np.array([0.8, -0.4, 2.0]),
        "sphere_radius_mm": bench.sphere.radius,
        "arm_zero_offset_deg": 1.25,
        "arm_tilt_deg": (0.3, -0.6),
        "radiometry": RadiometricScale(np.array([2.0, 3.0, 4.0])),
        "residuals": {"outline_px": 0.24, "arm_deg": 0.1},
        "rig": "sim",
    }
    return RigCalibration(**{**fields, **changes})


def test_rig_calibration_round_trips_and_sets_the_bench(tmp_path):
    cal = rig_calibration()
    s = Session.create(
        tmp_path / "s",
        bench=sim_bench(),
        plan=plans.dense(GRID),
        angles_deg=ANGLES,
        exposures_s=EXPOSURES,
        calibration=cal,
    )
    again = Session.open(s.folder)
    assert again.rig_calibration.to_dict() == cal.to_dict()
    assert again.calibration.scale.tolist() == [2.0, 3.0, 4.0]  # what the scan bins with
    # session.json keeps the nominal bench; Session.bench is the calibrated one.
    assert again.info["bench"] == session_mod.bench_to_dict(sim_bench())
    np.testing.assert_allclose(again.nominal_bench.sphere.centre, sim_bench().sphere.centre)
    np.testing.assert_allclose(again.bench.sphere.centre, cal.sphere_centre_mm)
    np.testing.assert_allclose(
        again.bench.arm.light_position(30.0), cal.bench(sim_bench()).arm.light_position(30.0)
    )
    # A radiometric scale alone replaces the rig calibration's radiometry, not the geometry.
    again.set_calibration(RadiometricScale(np.array([5.0, 5.0, 5.0])))
    third = Session.open(s.folder)
    assert third.calibration.scale.tolist() == [5.0, 5.0, 5.0]
    assert third.rig_calibration.arm_zero_offset_deg == 1.25


def test_older_radiometry_only_sessions_still_open(tmp_path):
    s = new_session(tmp_path / "old")  # stores a radiometry-only RadiometricScale, as before
    assert "schema" not in s.info["calibration"] and "scale" in s.info["calibration"]
    again = Session.open(s.folder)
    assert again.calibration.scale.tolist() == [1, 1, 1]
    assert again.rig_calibration is None
    np.testing.assert_allclose(again.bench.sphere.centre, sim_bench().sphere.centre)


def test_a_session_with_an_unknown_calibration_schema_is_refused(tmp_path):
    s = new_session(tmp_path / "s")
    info = json.loads((s.folder / "session.json").read_text())
    info["calibration"] = {**rig_calibration().to_dict(), "schema": 99}
    (s.folder / "session.json").write_text(json.dumps(info))
    with pytest.raises(FormatError, match="unknown calibration schema 99"):
        Session.open(s.folder)
    info["calibration"] = "garbage"
    (s.folder / "session.json").write_text(json.dumps(info))
    with pytest.raises(FormatError, match="calibration: expected a JSON object"):
        Session.open(s.folder)
