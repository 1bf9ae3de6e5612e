"""Errors a rig can raise: one-line messages an operator can act on.

:class:`DeviceError` (the base) and :class:`SoftLimitError` are part of the device protocols
(:mod:`core.acquisition.protocols`) and re-exported here with the drivers' own errors.
"""

from __future__ import annotations

from core.acquisition.protocols import DeviceError as DeviceError
from core.acquisition.protocols import SoftLimitError as SoftLimitError

try:  # pyserial lets termios.error out of tcflush/tcsetattr; it is not an OSError
    from termios import error as TermiosError
except ImportError:  # no termios (Windows): nothing extra to catch
    TermiosError = OSError  # type: ignore[misc, assignment]


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A device did not answer, or a move did not finish, within its time limit."""


class DeviceConnectionError(DeviceError, ConnectionError):
    """The link to a device is down and bounded reconnects did not bring it back."""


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
