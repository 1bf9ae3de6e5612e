"""A one-axis motion model: trapezoidal moves, decelerating stops, settle time, homing, alarms.

The simulators drive it with an injectable clock, so a test's :class:`~devices.clock.FakeClock`
decides how far a move has gone. Positions are in the simulator's own units (counts or
microsteps); the model does not round, the register or ASCII layer does.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

from devices.protocols import Clock


@dataclass(frozen=True)
class _Phase:
    """Constant acceleration from ``t0``: x(t) = x0 + v0·τ + a·τ²/2, τ = t − t0 < duration."""

    t0: float
    x0: float
    v0: float
    a: float
    duration: float

    def at(self, t: float) -> tuple[float, float]:
        tau = min(max(t - self.t0, 0.0), self.duration)
        return self.x0 + self.v0 * tau + 0.5 * self.a * tau * tau, self.v0 + self.a * tau


def _trapezoid(t0: float, x0: float, x1: float, vmax: float, accel: float) -> list[_Phase]:
    """Phases of a rest-to-rest move from ``x0`` to ``x1``."""
    d = abs(x1 - x0)
    if d == 0:
        return []
    s = math.copysign(1.0, x1 - x0)
    t_acc = vmax / accel
    d_acc = 0.5 * accel * t_acc * t_acc
    if 2 * d_acc > d:  # triangular profile: never reaches vmax
        t_acc = math.sqrt(d / accel)
        d_acc = d / 2
    vpeak = accel * t_acc
    t_cruise = (d - 2 * d_acc) / vpeak
    phases = [_Phase(t0, x0, 0.0, s * accel, t_acc)]
    t, x = t0 + t_acc, x0 + s * d_acc
    if t_cruise > 0:
        phases.append(_Phase(t, x, s * vpeak, 0.0, t_cruise))
        t, x = t + t_cruise, x + s * vpeak * t_cruise
    phases.append(_Phase(t, x, s * vpeak, -s * accel, t_acc))
    return phases


class MotionAxis:
    """One simulated axis, thread-safe (the simulator thread and a test thread both use it).

    Parameters
    ----------
    clock
        Time source; the model is evaluated lazily at ``clock.monotonic()``.
    speed
        Default cruise speed, units per second.
    accel
        Acceleration and deceleration, units per second².
    settle_s
        Time after motion ends before the axis reports in-position.
    position
        Start position.
    homed
        Whether the axis starts referenced.
    home_position
        Where homing ends.
    """

    def __init__(
        self,
        clock: Clock,
        *,
        speed: float,
        accel: float,
        settle_s: float = 0.0,
        position: float = 0.0,
        homed: bool = False,
        home_position: float = 0.0,
    ) -> None:
        self.clock = clock
        self.speed = float(speed)
        self.accel = float(accel)
        self.settle_s = float(settle_s)
        self.home_position = float(home_position)
        self._homed = homed
        self._alarm_code = 0
        #: Fault hook: seconds a reset takes to clear the alarm (real drives take a scan cycle).
        self.reset_delay_s = 0.0
        self._clears_at: float | None = None
        self.stalled = False  # fault hook: motion freezes but the axis still says "moving"
        self.target = float(position)
        self._rest = float(position)
        self._phases: list[_Phase] = []
        self._end = clock.monotonic()
        self._homing = False
        self._lock = threading.RLock()

    # -- state --------------------------------------------------------------------------------
    def _update(self, now: float) -> None:
        """Finish the profile once its time has passed (homing sets ``homed`` here)."""
        if self._phases and now >= self._end and not self.stalled:
            self._rest = self._phases[-1].at(self._end)[0]
            self._phases = []
            if self._homing:
                self._homing = False
                self._homed = True

    def position(self) -> float:
        """Position now."""
        with self._lock:
            now = self.clock.monotonic()
            self._update(now)
            if not self._phases:
                return self._rest
            if self.stalled:
                return self._stall_position
            for phase in self._phases:
                if now < phase.t0 + phase.duration:
                    return phase.at(now)[0]
            return self._phases[-1].at(now)[0]

    def moving(self) -> bool:
        """Whether a profile (move, stop ramp or homing) is running."""
        with self._lock:
            self._update(self.clock.monotonic())
            return bool(self._phases)

    def in_position(self) -> bool:
        """Motion ended at least ``settle_s`` ago, at the target, with no alarm."""
        with self._lock:
            now = self.clock.monotonic()
            self._update(now)
            return (
                not self._phases
                and now >= self._end + self.settle_s
                and abs(self._rest - self.target) < 1e-6
                and not self.alarm_code
            )

    @property
    def homed(self) -> bool:
        """The axis has its reference (set when a homing move arrives)."""
        with self._lock:
            self._update(self.clock.monotonic())
            return self._homed

    @property
    def alarm_code(self) -> int:
        """The latched alarm's code (0: none); a reset clears it ``reset_delay_s`` later."""
        if self._clears_at is not None and self.clock.monotonic() >= self._clears_at:
            self._alarm_code, self._clears_at = 0, None
        return self._alarm_code

    @property
    def alarm(self) -> bool:
        """An alarm is latched (``alarm_code`` non-zero)."""
        return self.alarm_code != 0

    # -- commands -----------------------------------------------------------------------------
    def move(self, target: float, speed: float | None = None) -> None:
        """Start an absolute move from the current position (a running move is replaced)."""
        with self._lock:
            self._start(float(target), speed or self.speed)
            self._homing = False

    def home(self, speed: float | None = None) -> None:
        """Move to the home position and mark the axis homed when it arrives."""
        with self._lock:
            self._start(self.home_position, speed or self.speed)
            self._homing = bool(self._phases)
            self._homed = not self._homing  # already at home: referenced at once

    def stop(self) -> None:
        """Decelerate to rest; the target becomes where it stops."""
        with self._lock:
            now = self.clock.monotonic()
            self._update(now)
            if not self._phases:
                return
            x, v = self._state(now)
            t_dec = abs(v) / self.accel
            self._phases = [_Phase(now, x, v, -math.copysign(self.accel, v), t_dec)] if v else []
            self._end = now + t_dec
            self._rest = x + v * t_dec / 2
            self.target = self._rest
            self._homing = False

    def raise_alarm(self, code: int) -> None:
        """Latch an alarm: motion stops dead, as a drive does on a fault."""
        with self._lock:
            x = self.position()
            self._phases, self._rest, self._homing = [], x, False
            self._end = self.clock.monotonic()
            self._alarm_code, self._clears_at = int(code), None

    def reset_alarm(self) -> None:
        """Clear a latched alarm (after ``reset_delay_s``)."""
        with self._lock:
            self._clears_at = self.clock.monotonic() + self.reset_delay_s

    def stall(self, stalled: bool = True) -> None:
        """Fault hook: freeze motion (still reporting moving) so waits must time out."""
        with self._lock:
            self._stall_position = self.position()
            self.stalled = stalled

    # -- internals ----------------------------------------------------------------------------
    def _state(self, now: float) -> tuple[float, float]:
        for phase in self._phases:
            if now < phase.t0 + phase.duration:
                return phase.at(now)
        return self._phases[-1].at(now)[0], 0.0

    def _start(self, target: float, speed: float) -> None:
        now = self.clock.monotonic()
        x = self.position()
        # Simplification: a new move starts from rest where the axis is now.
        self._phases = _trapezoid(now, x, target, abs(speed), self.accel)
        self._end = now + sum(p.duration for p in self._phases)
        self._rest = target if self._phases else x
        self.target = target
