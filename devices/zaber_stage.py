"""The sample-changer stage speaking Zaber ASCII over pyserial: driver ``zaber``.

The port is opened with :func:`serial.serial_for_url`, so a device path (``/dev/ttyUSB0``),
a pty path and ``socket://host:port`` all work with the same code.
"""

from __future__ import annotations

import contextlib
import threading
import time

import serial

from .axis_base import PolledAxis
from .clock import RealClock
from .errors import (
    DeviceAlarmError,
    DeviceConnectionError,
    DeviceError,
    DeviceRejectedError,
    DeviceTimeoutError,
    MoveStoppedError,
    ProtocolError,
    TermiosError,
)
from .protocols import AxisStatus, Clock, SoftLimits
from .settings import Section
from .zaber_ascii import NO_REFERENCE, Reply, command_line, is_message, parse_reply

#: What the serial layer raises when the port fails under it (an adapter unplugged, a pty whose
#: other end closed: ``termios.error`` (5, EIO) from ``reset_input_buffer``), or when
#: its settings are refused or a dead descriptor is polled (``ValueError``).
LINK_ERRORS: tuple[type[BaseException], ...] = (
    serial.SerialException,
    OSError,
    TermiosError,
    ValueError,
)


class ZaberStage(PolledAxis):
    """A linear axis on a Zaber ASCII device (satisfies :class:`~devices.protocols.LinearAxis`).

    Parameters
    ----------
    url
        Serial port or pyserial URL.
    limits
        Soft limits in millimetres, checked before anything is sent.
    microsteps_per_mm
        Device units per millimetre.
    device, axis
        Zaber device number and axis number.
    baudrate
        115200 for Zaber ASCII out of the box.
    timeout_s
        How long one reply may take.
    retries
        Extra tries after a timeout or a garbled reply, before the error is raised.
    clock, poll_s, move_timeout_s, home_timeout_s, tolerance_mm, name
        As for :class:`~devices.modbus_turntable.ModbusTurntable`.
    """

    units = "mm"

    def __init__(
        self,
        url: str,
        *,
        limits: SoftLimits,
        microsteps_per_mm: float,
        device: int = 1,
        axis: int = 1,
        baudrate: int = 115200,
        timeout_s: float = 0.5,
        retries: int = 2,
        clock: Clock | None = None,
        poll_s: float = 0.05,
        move_timeout_s: float = 60.0,
        home_timeout_s: float = 120.0,
        tolerance_mm: float = 0.01,
        name: str = "stage",
    ) -> None:
        self.url = url
        self.limits = limits
        self.microsteps_per_mm = microsteps_per_mm
        self.device = device
        self.axis = axis
        self.baudrate = baudrate
        self.timeout_s = timeout_s
        self.retries = retries
        self._init_axis(
            clock=clock or RealClock(),
            poll_s=poll_s,
            move_timeout_s=move_timeout_s,
            home_timeout_s=home_timeout_s,
            name=name,
        )
        self.tolerance_mm = tolerance_mm
        self.sent: list[bytes] = []  # every command line written, for logs and tests
        self.reconnect_count = 0
        self._opened_once = False
        self._port: serial.SerialBase | None = None
        self._lock = threading.RLock()  # one exchange at a time; stop() waits at most one reply

    # -- link ---------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the port and check that the device answers."""
        with self._lock:
            self._open_port()
            self.status()

    def close(self) -> None:
        """Close the port (idempotent); the stage keeps doing what it was told."""
        with self._lock:
            self._drop_port()

    # -- one exchange -------------------------------------------------------------------------
    def command(self, text: str, *, axis: int | None = None, check: bool = True) -> Reply:
        """Send one command and return its reply, retrying timeouts, garbled replies and a
        dropped link (the port is reopened) at most ``retries`` times.

        Raises :class:`DeviceRejectedError` naming the reason for ``RJ`` when ``check``.
        """
        line = command_line(self.device, text, axis)
        shown = line.decode("ascii").strip()
        with self._lock:
            problem: DeviceError | None = None
            lost: DeviceConnectionError | None = None  # the first link failure, if any
            for _ in range(self.retries + 1):
                try:
                    reply = self._exchange(line)
                except (ProtocolError, DeviceTimeoutError, DeviceConnectionError) as err:
                    problem = err
                    if lost is None and isinstance(err, DeviceConnectionError):
                        lost = err
                    continue
                if check and not reply.ok:
                    raise DeviceRejectedError(
                        f"{self.name}: device rejected {shown!r}: {reply.data}", reason=reply.data
                    )
                return reply
            tries = self.retries + 1
            if isinstance(problem, DeviceTimeoutError):
                raise DeviceTimeoutError(
                    f"{self.name}: no reply from {self.url} to {shown!r} "
                    f"within {self.timeout_s:g} s ({tries} tries)"
                )
            if isinstance(problem, DeviceConnectionError):
                # A port that failed and then would not reopen (an adapter pulled): say both.
                text = str(problem)
                if lost is not None and lost is not problem and str(lost) != text:
                    text = f"{lost}; then {text.removeprefix(f'{self.name}: ')}"
                raise DeviceConnectionError(f"{text} ({tries} tries)")
            raise ProtocolError(f"{self.name}: {problem} in answer to {shown!r} ({tries} tries)")

    def _exchange(self, line: bytes) -> Reply:
        port = self._open_port()
        try:
            port.reset_input_buffer()  # a late reply to an earlier try must not answer this one
            port.write(line)
            self.sent.append(line)
            deadline = time.monotonic() + self.timeout_s  # I/O time is real, not the clock's
            while True:
                raw = port.readline()
                if not raw.endswith(b"\n"):
                    raise DeviceTimeoutError(f"{self.name}: no reply")
                if not is_message(raw):
                    continue  # '#' info and '!' alert lines
                reply = parse_reply(raw)
                if reply.device == self.device:
                    return reply
                if time.monotonic() > deadline:  # only other devices on a daisy chain talk
                    raise DeviceTimeoutError(f"{self.name}: no reply")
        except DeviceError:
            raise  # DeviceTimeoutError is an OSError too: keep it from the handler below
        except LINK_ERRORS as err:
            self._drop_port()
            raise DeviceConnectionError(
                f"{self.name}: link to {self.url} failed: {_describe(err)}"
            ) from err

    def _open_port(self) -> serial.SerialBase:
        # Also the reconnect: a dropped socket or re-plugged adapter is reopened on next use.
        if self._port is None:
            try:
                self._port = serial.serial_for_url(
                    self.url,
                    baudrate=self.baudrate,
                    timeout=self.timeout_s,
                    write_timeout=self.timeout_s,
                )
            except LINK_ERRORS as err:
                raise DeviceConnectionError(
                    f"{self.name}: cannot open {self.url}: {_describe(err)}"
                ) from err
            self.reconnect_count += self._opened_once
            self._opened_once = True
        return self._port

    def _drop_port(self) -> None:
        port, self._port = self._port, None
        if port is None:
            return
        sock = getattr(port, "_socket", None)
        if sock is not None:
            # pyserial's socket:// close() skips socket.close() when shutdown() fails (the peer
            # already hung up), leaking the fd, and then sleeps 0.3 s; close the socket here.
            sock.close()
            port._socket = None
            port.is_open = False
        with contextlib.suppress(*LINK_ERRORS):  # broken: just let it go
            port.close()

    # -- reads --------------------------------------------------------------------------------
    def _mm(self, data: str) -> float:
        try:
            return int(data) / self.microsteps_per_mm
        except ValueError as err:
            raise ProtocolError(f"{self.name}: position {data!r} is not an integer") from err

    def position(self) -> float:
        """Actual position in millimetres (``get pos``)."""
        return self._mm(self.command("get pos", axis=self.axis).data)

    def status(self) -> AxisStatus:
        """Position and state from one ``get pos`` reply."""
        reply = self.command("get pos", axis=self.axis)
        position = self._mm(reply.data)
        at_target = self.target is None or abs(position - self.target) <= self.tolerance_mm
        return AxisStatus(
            position=position,
            moving=reply.busy,
            in_position=not reply.busy and not reply.fault and at_target,
            homed=reply.flag != NO_REFERENCE,
            alarm=reply.fault,
            alarm_code=reply.flag if reply.fault else None,
        )

    # -- motion -------------------------------------------------------------------------------
    def start_move(self, target: float) -> None:
        """Check limits, then send ``move abs`` in microsteps."""
        mm = self.limits.check(target, axis=self.name, units="mm")
        steps = round(mm * self.microsteps_per_mm)
        self._raise_if_alarm(self.status())
        self._begin_move()
        self.target = mm
        self.command(f"move abs {steps}", axis=self.axis)

    def home(self, *, timeout: float | None = None) -> AxisStatus:
        """Send ``home`` to the device and wait until IDLE and referenced."""
        self._begin_home()
        self.command("home")
        return self.wait(timeout=timeout)

    def _send_stop(self) -> None:
        """Send ``stop`` to the whole device: retried, reopens the port."""
        self.command("stop", check=False)

    # -- helpers ------------------------------------------------------------------------------
    def _raise_if_alarm(self, st: AxisStatus) -> None:
        if st.alarm:
            raise DeviceAlarmError(
                f"{self.name}: device reports fault {st.alarm_code} at {st.position:g} mm",
                code=st.alarm_code,
            )

    def _finished(self, st: AxisStatus) -> AxisStatus:
        if self._homing:
            self._homing = False
            if not st.homed:
                kind = MoveStoppedError if self._stopped.is_set() else DeviceError
                raise kind(f"{self.name}: homing ended without a reference position")
            return st
        if self.target is not None and not st.in_position:
            kind = MoveStoppedError if self._stopped.is_set() else DeviceError
            raise kind(f"{self.name}: stopped at {st.position:g} mm, short of {self.target:g} mm")
        return st


def _describe(err: BaseException) -> str:
    """A transport error as text: ``termios.error`` is a bare ``(errno, text)`` tuple."""
    args = getattr(err, "args", ())
    if isinstance(err, TermiosError) and len(args) == 2 and isinstance(args[0], int):
        return f"[Errno {args[0]}] {args[1]}"
    return str(err) or type(err).__name__


def from_settings(
    sec: Section, *, limits: SoftLimits, clock: Clock | None = None, name: str = "stage"
) -> ZaberStage:
    """Driver ``zaber``: keys ``port``, ``microsteps_per_mm`` and the optional ones."""
    stage = ZaberStage(
        sec.str("port"),
        limits=limits,
        microsteps_per_mm=sec.float("microsteps_per_mm", positive=True),
        device=sec.int("device", 1, min=1, max=99),
        axis=sec.int("axis", 1, min=1, max=9),
        baudrate=sec.int("baudrate", 115200, min=300, max=4_000_000),
        timeout_s=sec.float("timeout_s", 0.5, positive=True),
        retries=sec.int("retries", 2, min=0, max=10),
        clock=clock,
        poll_s=sec.float("poll_s", 0.05, positive=True),
        move_timeout_s=sec.float("move_timeout_s", 60.0, positive=True),
        home_timeout_s=sec.float("home_timeout_s", 120.0, positive=True),
        tolerance_mm=sec.float("tolerance_mm", 0.01, min=0.0),
        name=name,
    )
    sec.finish()
    return stage
