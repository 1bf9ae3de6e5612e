"""The motion model and the clocks, without any transport."""

from __future__ import annotations

import pytest

from devices.clock import FakeClock, RealClock
from devices.errors import SoftLimitError
from devices.protocols import AxisStatus, Clock, SoftLimits
from devices.sim.motion import MotionAxis


def test_clocks_satisfy_the_protocol():
    assert isinstance(RealClock(), Clock)
    assert isinstance(FakeClock(), Clock)


def test_fake_clock_advances_instantly_and_never_backwards():
    c = FakeClock(5.0)
    c.sleep(100.0)
    c.advance(-3.0)
    assert c.monotonic() == 105.0


def test_trapezoid_reaches_target_in_expected_time():
    c = FakeClock()
    ax = MotionAxis(c, speed=10.0, accel=10.0, settle_s=0.5)
    ax.move(100.0)  # 1 s up, 9 s cruise, 1 s down
    c.advance(0.5)
    assert ax.position() == pytest.approx(1.25)
    c.advance(5.5)
    assert ax.position() == pytest.approx(55.0)
    assert ax.moving()
    c.advance(5.0)
    assert ax.position() == pytest.approx(100.0) and not ax.moving()
    assert not ax.in_position()  # still settling
    c.advance(0.5)
    assert ax.in_position()


def test_triangular_profile_and_decelerating_stop():
    c = FakeClock()
    ax = MotionAxis(c, speed=100.0, accel=10.0)
    ax.move(10.0)  # never reaches full speed: 1 s up, 1 s down
    c.advance(1.0)
    assert ax.position() == pytest.approx(5.0)
    ax.stop()  # at 10 units/s: 1 s more, 5 units more
    assert ax.moving()
    c.advance(2.0)
    assert not ax.moving() and ax.position() == pytest.approx(10.0)


def test_home_sets_homed_on_arrival_and_alarm_freezes():
    c = FakeClock()
    ax = MotionAxis(c, speed=10.0, accel=100.0, position=50.0)
    ax.home()
    assert not ax.homed and ax.moving()
    c.advance(10.0)
    assert ax.homed and ax.position() == 0.0
    ax.move(30.0)
    c.advance(1.0)
    ax.raise_alarm(5)
    frozen = ax.position()
    c.advance(10.0)
    assert ax.position() == frozen and ax.alarm and not ax.moving() and not ax.in_position()


def test_soft_limits_refuse_and_name_the_axis():
    lim = SoftLimits(-10.0, 10.0)
    assert lim.check(3) == 3.0
    with pytest.raises(SoftLimitError, match=r"arm: target 11 deg is outside .*\[-10, 10\]"):
        lim.check(11, axis="arm", units="deg")
    with pytest.raises(SoftLimitError):
        lim.check(float("nan"))
    with pytest.raises(ValueError):
        SoftLimits(1.0, 0.0)


def test_axis_status_is_frozen():
    st = AxisStatus(1.0, False, True, True)
    with pytest.raises(AttributeError):
        st.position = 2.0  # type: ignore[misc]
