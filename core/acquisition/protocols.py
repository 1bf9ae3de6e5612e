"""What the scan and the calibration need from a rig: axes, a camera, and what they return.

These are structural (:class:`typing.Protocol`, runtime-checkable), so a lab's own driver
satisfies them without inheriting from brdflab; ``isinstance`` checks that the members exist,
not their signatures (the driver tests check behaviour). They live in the lowest layer that
uses them, as ophyd-async keeps its protocols: :mod:`core.acquisition.scan` and
:mod:`core.acquisition.calibration.procedure` are written against them, the drivers in
:mod:`devices` implement them, and :mod:`devices.protocols` re-exports them (with the
drivers' :class:`~devices.protocols.Clock`). No I/O here.

:class:`DeviceError` is the base of every error a device raises through these methods, and
:class:`SoftLimitError` the one :meth:`SoftLimits.check` raises; the drivers' other errors
(timeouts, alarms, lost links) subclass :class:`DeviceError` in :mod:`devices.errors`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

from core.errors import BrdflabError


class DeviceError(BrdflabError):
    """A device refused, failed or could not be reached; ``str(err)`` says which and why."""


class SoftLimitError(DeviceError):
    """A target lies outside the axis's soft limits; nothing was sent to the device."""


@dataclass(frozen=True)
class SoftLimits:
    """The closed range an axis may be commanded to, in the axis's user units.

    Checked by the driver before anything is sent, so no command can pass them.
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.low > self.high:
            raise ValueError(f"soft limits must be finite with low <= high, got {self}")

    def __contains__(self, value: float) -> bool:
        return self.low <= value <= self.high

    def check(self, target: float, *, axis: str = "axis", units: str = "") -> float:
        """Return ``target`` as a float, or raise :class:`SoftLimitError` naming the limits."""
        value = float(target)
        if not math.isfinite(value) or value not in self:
            unit = f" {units}" if units else ""
            by = ""  # how far out, so that a target a hair beyond a limit is seen to be
            if math.isfinite(value):
                side = "above the upper" if value > self.high else "below the lower"
                by = f" ({max(value - self.high, self.low - value):.3g}{unit} {side} limit)"
            raise SoftLimitError(
                f"{axis}: target {_exact(value)}{unit} is outside the soft limits "
                f"[{_exact(self.low)}, {_exact(self.high)}]{unit}{by}; nothing was sent"
            )
        return value


def _exact(x: float) -> str:
    """``x`` short (``:g``) where that is exact, else all the digits it takes (``repr``): a
    target of 170.0004 must not read as 170 next to a limit of 170."""
    short = f"{x:g}"
    return short if not math.isfinite(x) or float(short) == x else repr(x)


@dataclass(frozen=True)
class AxisStatus:
    """One reading of an axis.

    Attributes
    ----------
    position
        Actual position in user units (degrees or millimetres).
    moving
        The axis is executing a move or homing.
    in_position
        Motion has finished and settled at the commanded target.
    homed
        The axis knows its reference position.
    alarm
        The device reports a fault; moves are refused until it is reset.
    alarm_code
        The device's code for the alarm (a number for Modbus drives, a flag such as
        ``"FS"`` for Zaber), ``None`` without an alarm.
    """

    position: float
    moving: bool
    in_position: bool
    homed: bool
    alarm: bool = False
    alarm_code: int | str | None = None


@runtime_checkable
class Axis(Protocol):
    """A motorised axis. Methods block at most their timeout; :meth:`stop` always works.

    ``move_to`` is ``start_move`` then ``wait``. A driver raises
    :class:`SoftLimitError` before sending a target outside ``limits``,
    :class:`~devices.errors.DeviceAlarmError` when the device reports an alarm, and
    :class:`~devices.errors.DeviceTimeoutError` when it does not answer or finish in time.
    """

    name: str
    units: str
    limits: SoftLimits

    def connect(self) -> None:
        """Open the link (idempotent) and read the device's state."""
        ...

    def close(self) -> None:
        """Close the link (idempotent); the axis does not move on close."""
        ...

    def position(self) -> float:
        """Actual position read from the device, in user units."""
        ...

    def status(self) -> AxisStatus:
        """Read position and state flags from the device."""
        ...

    def start_move(self, target: float) -> None:
        """Command an absolute move and return without waiting."""
        ...

    def wait(self, *, timeout: float | None = None) -> AxisStatus:
        """Block until motion ends; raise if it ends in an alarm, a stop, or late."""
        ...

    def move_to(self, target: float, *, timeout: float | None = None) -> AxisStatus:
        """Move to ``target`` and wait until the axis is in position."""
        ...

    def home(self, *, timeout: float | None = None) -> AxisStatus:
        """Find the reference position and wait until homed."""
        ...

    def stop(self) -> None:
        """Stop motion now. Never checks limits or state, retries, reconnects if it must."""
        ...


@runtime_checkable
class RotaryAxis(Axis, Protocol):
    """An axis in degrees: the light arm (role ``turntable``)."""


@runtime_checkable
class LinearAxis(Axis, Protocol):
    """An axis in millimetres: the sample changer (role ``stage``)."""


@dataclass(frozen=True)
class RawFrame:
    """One raw exposure on disk, as a camera wrote it.

    Attributes
    ----------
    path
        The raw file (DNG or the vendor's raw format).
    exposure_s
        Exposure time actually used, in seconds.
    metadata
        What the camera reported: ISO, aperture, timestamp, serial, temperature, ...
    """

    path: Path
    exposure_s: float
    metadata: Mapping[str, object] = field(default_factory=dict)


@runtime_checkable
class Camera(Protocol):
    """A camera that captures raw brackets to files (drivers in :mod:`devices.cameras`).

    ``capture_bracket`` raises :class:`DeviceError` when it cannot capture
    and :class:`~devices.errors.DeviceTimeoutError` when frames do not arrive in time. The
    frames' ``exposure_s`` is the time the camera actually used (read back from the raw
    where possible), which the HDR merge relies on.
    """

    name: str

    def connect(self) -> None:
        """Open the camera (idempotent)."""
        ...

    def close(self) -> None:
        """Release the camera (idempotent)."""
        ...

    def set_exposure(self, seconds: float) -> float:
        """Set the exposure time; return the nearest time the camera supports."""
        ...

    def capture_bracket(
        self, exposures_s: Sequence[float], directory: Path, stem: str
    ) -> list[RawFrame]:
        """Capture one raw frame per exposure into ``directory`` as ``{stem}_{i}.<ext>``."""
        ...

    def metadata(self) -> Mapping[str, object]:
        """Model, serial, sensor size, black and white levels, CFA pattern."""
        ...


@dataclass
class ScanDevices:
    """The rig's devices, connected: what the scan and the calibration take.

    Attributes
    ----------
    turntable : RotaryAxis
        The light arm (degrees).
    camera : Camera
    stage : LinearAxis or None
        The sample changer; needed only to photograph the white reference.
    """

    turntable: RotaryAxis
    camera: Camera
    stage: LinearAxis | None = None
