"""The Plan page's schedule is the scan the runner plans: one estimate for both."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.gui.arm_polar import schedule_for
from app.gui.scan_source import scan_source
from app.scan_estimate import schedule_scan
from app.scan_runner import open_scan
from core import plans
from core.acquisition.scan import Binned
from core.acquisition.session import Session
from core.errors import ConfigError
from core.plans import ARM_ANGLES
from devices.clock import FakeClock
from devices.config import load_rig

from .sim_plan import tiny_plan
from .test_gui import nominal_calibration


def test_the_plan_page_shows_the_arm_angles_and_time_the_scan_uses(tmp_path):
    plan, cal = tiny_plan(), nominal_calibration()
    shown = schedule_for("sim-small", plan, calibration=cal)["schedule"]
    with open_scan("sim-small", plan, tmp_path / "s", clock=FakeClock(), calibration=cal) as run:
        planned = run.schedule
    assert shown.angles_deg.size == 5
    assert np.array_equal(shown.angles_deg, planned.angles_deg)
    assert shown.estimated_s == planned.estimated_s


def test_a_photo_plan_is_scanned_at_its_own_arm_angles_in_one_sweep(tmp_path):
    base = tiny_plan()
    plan = plans.Plan("photos-2", "pullpush", base.grid, base.bins, data={ARM_ANGLES: [70.0, 20.0]})
    cal = dataclasses.replace(nominal_calibration(), rig="sim-small")
    with open_scan("sim-small", plan, tmp_path / "s", clock=FakeClock(), calibration=cal) as run:
        assert run.schedule.angles_deg.tolist() == [20.0, 70.0]  # from the arm's 0°
        binned = sum(isinstance(ev, Binned) for ev in run)
    assert binned == 2 and Session.open(tmp_path / "s").angles_deg == [20.0, 70.0]


def test_a_photo_plan_beyond_the_turntable_limits_is_refused(tmp_path):
    base = tiny_plan()
    plan = plans.Plan("photos-1", "pullpush", base.grid, base.bins, data={ARM_ANGLES: [175.0]})
    with pytest.raises(
        ConfigError,
        match=r"arm angle 175.0°, outside rig sim-small's turntable limits \[-170, 170\]",
    ):
        schedule_scan(load_rig("sim-small"), plan)


def test_the_gui_source_can_stop_the_axes_while_the_runner_sets_up(tmp_path):
    """The Scan page's Abort during the setup (the calibration moves the arm and the stage)
    reaches the axes of a rig the runner connected itself."""
    seen = []
    src = scan_source(tiny_plan(), rig="sim-small", session=tmp_path / "s", clock=FakeClock())

    class Axis:
        def stop(self):
            seen.append("stop")

    src.stop()  # nothing connected yet: nothing to stop, no error
    src._link = type("Link", (), {"axes": {"turntable": Axis(), "stage": Axis()}})()
    src.stop()
    assert seen == ["stop", "stop"]
    # The runner hands its link over before connecting it.
    got = []
    cal = dataclasses.replace(nominal_calibration(), rig="sim-small")
    with open_scan(
        "sim-small", tiny_plan(), tmp_path / "t", clock=FakeClock(), calibration=cal,
        on_link=got.append,
    ) as run:  # fmt: skip
        assert got == [run.link]
