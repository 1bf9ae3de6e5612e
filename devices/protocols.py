"""What the scan needs from a rig: rotary and linear axes, a camera, and a clock.

The axis and camera protocols, and the values they exchange, are core's
(:mod:`core.acquisition.protocols`, the lowest layer that uses them: the scan and the
calibration are written against them); they are re-exported here, so a driver or a plugin
imports everything it implements from one place. :class:`Clock` is the drivers' own: time as
drivers and simulators see it (the scan takes a plain monotonic callable).

These are structural (:class:`typing.Protocol`, runtime-checkable), so a lab's own driver
satisfies them without inheriting from brdflab. ``isinstance`` checks that the members exist,
not their signatures; the driver tests check behaviour.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from core.acquisition.protocols import (
    Axis,
    AxisStatus,
    Camera,
    LinearAxis,
    RawFrame,
    RotaryAxis,
    SoftLimits,
)

# Re-exported: drivers and plugins implement these.
__all__ = [
    "Axis",
    "AxisStatus",
    "Camera",
    "Clock",
    "LinearAxis",
    "RawFrame",
    "RotaryAxis",
    "SoftLimits",
]


@runtime_checkable
class Clock(Protocol):
    """Time as drivers and simulators see it (see :mod:`devices.clock`)."""

    def monotonic(self) -> float:
        """Seconds on a monotonic clock."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait ``seconds`` (a fake clock advances instead)."""
        ...
