"""Clocks for drivers and simulators: the real one, and a fake one that tests advance instantly.

Drivers poll and time out through a :class:`~devices.protocols.Clock`, and simulators move
through one, so a test that shares a :class:`FakeClock` between both runs a ten-second move in
a few milliseconds and never sleeps (the sim-motor pattern of ophyd-async).
"""

from __future__ import annotations

import threading
import time


class RealClock:
    """Wall time: :func:`time.monotonic` and :func:`time.sleep`."""

    def monotonic(self) -> float:
        """Seconds on a monotonic clock."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """Block for ``seconds`` (nothing for zero or less)."""
        if seconds > 0:
            time.sleep(seconds)


class FakeClock:
    """A clock that only moves when told: :meth:`sleep` advances it and returns at once.

    Thread-safe, because a simulator thread reads it while a test thread advances it.

    Parameters
    ----------
    start
        The initial reading in seconds.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)
        self._lock = threading.Lock()

    def monotonic(self) -> float:
        """The current fake time in seconds."""
        with self._lock:
            return self._now

    def sleep(self, seconds: float) -> None:
        """Advance by ``seconds`` without blocking."""
        self.advance(seconds)

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (negative values are ignored: time never runs back)."""
        with self._lock:
            self._now += max(0.0, float(seconds))
