"""The Plan page's schedule is the scan the runner plans: one estimate for both."""

from __future__ import annotations

import numpy as np

from app.gui.arm_polar import schedule_for
from app.scan_runner import open_scan
from devices.clock import FakeClock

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
