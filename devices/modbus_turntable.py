"""The light-arm turntable over Modbus TCP or RTU: drivers ``modbus-tcp`` and ``modbus-rtu``.

Device logic only; registers travel through :class:`~devices.modbus_transport.ModbusTransport`.
Positions are degrees; the :class:`~devices.modbus_map.RegisterMap` converts to counts.
"""

from __future__ import annotations

from .axis_base import PolledAxis
from .clock import RealClock
from .errors import DeviceAlarmError, DeviceError, MoveStoppedError
from .modbus_map import RegisterMap, int32_to_registers, registers_to_int32
from .modbus_transport import ModbusTransport
from .protocols import AxisStatus, Clock, SoftLimits
from .settings import Section


class ModbusTurntable(PolledAxis):
    """A rotary axis behind a Modbus register map (a :class:`~devices.protocols.RotaryAxis`).

    Parameters
    ----------
    transport
        Register I/O (TCP or RTU).
    register_map
        Addresses, word order, command codes, status bits, scaling.
    limits
        Soft limits in degrees, checked before anything is sent.
    clock
        Time for polling and move timeouts.
    speed_deg_s
        Speed written before every move.
    poll_s
        Interval between status reads while waiting.
    move_timeout_s, home_timeout_s
        Default limits for :meth:`wait` after a move and after homing.
    tolerance_deg
        How far from the target a finished move may end and still count as arrived.
    start_grace_s
        How long after the move command an idle, in-position status away from the target is
        read as "not started yet" (drives raise the moving bit a scan cycle or more late).
    name
        Label in messages.
    """

    units = "deg"

    def __init__(
        self,
        transport: ModbusTransport,
        *,
        register_map: RegisterMap | None = None,
        limits: SoftLimits,
        clock: Clock | None = None,
        speed_deg_s: float = 20.0,
        poll_s: float = 0.05,
        move_timeout_s: float = 60.0,
        home_timeout_s: float = 120.0,
        tolerance_deg: float = 0.05,
        start_grace_s: float = 0.5,
        name: str = "turntable",
    ) -> None:
        self.transport = transport
        self.map = register_map or RegisterMap()
        self.limits = limits
        self._init_axis(
            clock=clock or RealClock(),
            poll_s=poll_s,
            move_timeout_s=move_timeout_s,
            home_timeout_s=home_timeout_s,
            name=name,
        )
        self.speed_deg_s = speed_deg_s
        self.tolerance_deg = tolerance_deg
        self.start_grace_s = start_grace_s
        self._commanded_at = 0.0
        self.last_position: float | None = None
        transport.name = name
        transport.on_reconnect = self._after_reconnect
        # Messages name registers as the rig file numbers them, not by protocol address.
        transport.base = self.map.base
        transport.names = self.map.labels()

    # -- link ---------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the link and read the actual position."""
        self.transport.connect()
        self.last_position = self.position()

    def close(self) -> None:
        """Close the link; the drive keeps doing what it was told."""
        self.transport.close()

    def _after_reconnect(self) -> None:
        # The arm may have moved (or stopped) while the link was down: never go on from a
        # remembered position.
        self.last_position = self.position()

    # -- reads --------------------------------------------------------------------------------
    def position(self) -> float:
        """Actual position in degrees, read from the drive."""
        a = self.map.address("actual")
        counts = registers_to_int32(self.transport.read(a, 2), self.map.word_order)
        self.last_position = self.map.to_degrees(counts)
        return self.last_position

    def status(self) -> AxisStatus:
        """Position, motion flags and alarm, in one block read."""
        words: dict[int, int] = {}
        for first, count in self.map.runs():  # one read with the default map
            words.update(enumerate(self.transport.read(first, count), start=first))

        def reg(name: str) -> int:
            return words[self.map.address(name)]

        a = self.map.address("actual")
        position = self.map.to_degrees(
            registers_to_int32([words[a], words[a + 1]], self.map.word_order)
        )
        self.last_position = position
        bits, word = self.map.bits, reg("status")
        alarm = bool(word >> bits.alarm & 1)
        return AxisStatus(
            position=position,
            moving=bool(word >> bits.moving & 1),
            in_position=bool(word >> bits.in_position & 1),
            homed=bool(word >> bits.homed & 1),
            alarm=alarm,
            alarm_code=reg("alarm_code") if alarm else None,
        )

    # -- motion -------------------------------------------------------------------------------
    def start_move(self, target: float) -> None:
        """Check limits and alarm, then write target, speed and the move command."""
        degrees = self.limits.check(target, axis=self.name, units="deg")
        counts = self.map.to_counts(degrees)
        speed = round(self.speed_deg_s * self.map.speed_units_per_degree_s)
        if not 0 < speed <= 0xFFFF:
            raise DeviceError(
                f"{self.name}: speed {self.speed_deg_s} deg/s does not fit the speed register"
            )
        self._raise_if_alarm(self.status())
        self._begin_move()
        self.transport.write(
            self.map.address("target"), int32_to_registers(counts, self.map.word_order)
        )
        self.transport.write(self.map.address("speed"), [speed])
        self.transport.write(self.map.address("command"), [self.map.commands.move])
        self.target = degrees
        self._commanded_at = self.clock.monotonic()

    def home(self, *, timeout: float | None = None) -> AxisStatus:
        """Send the home command and wait until the drive reports homed."""
        self._raise_if_alarm(self.status())
        self._begin_home()
        self.transport.write(self.map.address("command"), [self.map.commands.home])
        return self.wait(timeout=timeout)

    def _send_stop(self) -> None:
        """Write the stop command."""
        self.transport.write(self.map.address("command"), [self.map.commands.stop])

    #: How long a drive may take to clear its alarm after the reset command (a scan cycle or a
    #: few; the simulator clears it at once).
    RESET_SETTLE_S = 0.5

    def reset_alarm(self) -> AxisStatus:
        """Send the reset command; the status once the alarm has cleared, or after
        :attr:`RESET_SETTLE_S` with it still set."""
        self.transport.write(self.map.address("command"), [self.map.commands.reset])
        deadline = self.clock.monotonic() + self.RESET_SETTLE_S
        st = self.status()
        while st.alarm and self.clock.monotonic() < deadline:
            self.clock.sleep(self.poll_s)
            st = self.status()
        return st

    # -- helpers ------------------------------------------------------------------------------
    def _idle(self, st: AxisStatus) -> bool:
        """Not moving and in position (or stopped), unless the drive has not started yet."""
        idle = not st.moving and (st.in_position or self._stopped.is_set())
        return idle and not self._not_started(st)

    def _timeout_detail(self, st: AxisStatus) -> str:
        return f", moving={st.moving}"

    def _not_started(self, st: AxisStatus) -> bool:
        """Idle and in position at the old place, just after the command: the drive lags."""
        return (
            not self._homing
            and not self._stopped.is_set()
            and self.target is not None
            and abs(st.position - self.target) > self.tolerance_deg
            and self.clock.monotonic() - self._commanded_at < self.start_grace_s
        )

    def _raise_if_alarm(self, st: AxisStatus) -> None:
        if st.alarm:
            raise DeviceAlarmError(
                f"{self.name}: drive alarm {st.alarm_code} at {st.position:g} deg; "
                "clear the cause, then reset the alarm",
                code=st.alarm_code,
            )

    def _finished(self, st: AxisStatus) -> AxisStatus:
        if self._homing:
            self._homing = False
            if self._stopped.is_set() and not st.homed:
                raise MoveStoppedError(f"{self.name}: homing stopped at {st.position:g} deg")
            if not st.homed:
                raise DeviceError(f"{self.name}: homing ended but the drive is not homed")
            return st
        if self.target is not None and abs(st.position - self.target) > self.tolerance_deg:
            if self._stopped.is_set():
                raise MoveStoppedError(
                    f"{self.name}: stopped at {st.position:g} deg, short of {self.target:g} deg"
                )
            raise DeviceError(
                f"{self.name}: move ended at {st.position:g} deg, "
                f"{abs(st.position - self.target):g} deg from the target {self.target:g} deg"
            )
        return st


def _common(sec: Section) -> dict:
    return {
        "device_id": sec.int("device_id", 1, min=0, max=247),
        "timeout": sec.float("timeout_s", 1.0, positive=True),
        "retries": sec.int("retries", 2, min=0, max=10),
        "reconnects": sec.int("reconnects", 2, min=0, max=10),
    }


def _driver_kwargs(sec: Section) -> dict:
    return {
        "speed_deg_s": sec.float("speed_deg_s", 20.0, positive=True),
        "poll_s": sec.float("poll_s", 0.05, positive=True),
        "move_timeout_s": sec.float("move_timeout_s", 60.0, positive=True),
        "home_timeout_s": sec.float("home_timeout_s", 120.0, positive=True),
        "tolerance_deg": sec.float("tolerance_deg", 0.05, min=0.0),
        "start_grace_s": sec.float("start_grace_s", 0.5, min=0.0),
    }


def from_tcp_settings(
    sec: Section, *, limits: SoftLimits, clock: Clock | None = None, name: str = "turntable"
) -> ModbusTurntable:
    """Driver ``modbus-tcp``: keys ``host``, ``port`` and the common ones (see docs/devices.md)."""
    host = sec.str("host")
    port = sec.int("port", 502, min=1, max=65535)
    common = _common(sec)
    device_id = common.pop("device_id")
    reconnects = common.pop("reconnects")
    kwargs = _driver_kwargs(sec)
    rmap = RegisterMap.from_section(sec.table("map"))
    sec.finish()
    transport = ModbusTransport.tcp(
        host, port, device_id=device_id, reconnects=reconnects, name=name, **common
    )
    return ModbusTurntable(
        transport, register_map=rmap, limits=limits, clock=clock, name=name, **kwargs
    )


def from_rtu_settings(
    sec: Section, *, limits: SoftLimits, clock: Clock | None = None, name: str = "turntable"
) -> ModbusTurntable:
    """Driver ``modbus-rtu``: keys ``port`` (device or pyserial URL), ``baudrate``, ``parity``..."""
    port = sec.str("port")
    serial = {
        "baudrate": sec.int("baudrate", 19200, min=300, max=4_000_000),
        "parity": sec.str("parity", "N", choices=("N", "E", "O")),
        "stopbits": sec.int("stopbits", 1, min=1, max=2),
        "bytesize": sec.int("bytesize", 8, min=5, max=8),
    }
    common = _common(sec)
    device_id = common.pop("device_id")
    reconnects = common.pop("reconnects")
    kwargs = _driver_kwargs(sec)
    rmap = RegisterMap.from_section(sec.table("map"))
    sec.finish()
    transport = ModbusTransport.rtu(
        port, device_id=device_id, reconnects=reconnects, name=name, **serial, **common
    )
    return ModbusTurntable(
        transport, register_map=rmap, limits=limits, clock=clock, name=name, **kwargs
    )
