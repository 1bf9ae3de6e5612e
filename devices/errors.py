"""Errors a rig can raise: one-line messages an operator can act on."""

from __future__ import annotations

from core.errors import BrdflabError

try:  # pyserial lets termios.error out of tcflush/tcsetattr; it is not an OSError
    from termios import error as TermiosError
except ImportError:  # no termios (Windows): nothing extra to catch
    TermiosError = OSError  # type: ignore[misc, assignment]


class DeviceError(BrdflabError):
    """A device refused, failed or could not be reached; ``str(err)`` says which and why."""


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer, or a move did not finish, within its time limit."""


class DeviceConnectionError(DeviceError, ConnectionError):
    """The link to a device is down and bounded reconnects did not bring it back."""


class SoftLimitError(DeviceError):
    """A target lies outside the axis's soft limits; nothing was sent to the device."""


class DeviceAlarmError(DeviceError):
    """The device reports an alarm (fault) and needs attention or a reset."""

    def __init__(self, message: str, code: int | str | None = None) -> None:
        super().__init__(message)
        self.code = code


class DeviceRejectedError(DeviceError):
    """The device understood the command and refused it, with a reason."""

    def __init__(self, message: str, reason: str = "") -> None:
        super().__init__(message)
        self.reason = reason


class ProtocolError(DeviceError):
    """A reply did not follow the protocol (garbled, truncated, wrong device)."""


class MoveStoppedError(DeviceError):
    """A move ended short of its target because :meth:`stop` was called."""
