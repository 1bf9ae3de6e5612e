"""A simulated Modbus turntable drive: a real pymodbus TCP server on 127.0.0.1.

The server's asyncio loop runs in its own thread. Registers follow a
:class:`~devices.modbus_map.RegisterMap` (the driver's defaults unless told otherwise) and a
:class:`~devices.sim.motion.MotionAxis` moves the arm on an injectable clock. Writes to the
read-only registers (actual position, status, alarm code) answer exception 2 (illegal
address), unknown command codes exception 3 (illegal value).

Fault hooks for tests: :meth:`TurntableSimulator.set_silent` (stop answering),
:meth:`~TurntableSimulator.drop_connections`, :meth:`~TurntableSimulator.raise_alarm`,
:meth:`~TurntableSimulator.fail_requests` (answer with an exception code) and
``sim.axis.stall()``.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from dataclasses import dataclass

from pymodbus import FramerType
from pymodbus.constants import ExcCodes
from pymodbus.pdu import ModbusPDU
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from devices.clock import RealClock
from devices.modbus_map import RegisterMap, int32_to_registers, registers_to_int32
from devices.protocols import Clock

from .motion import MotionAxis

_WRITE_CODES = {6, 16, 23}


@dataclass(frozen=True)
class Request:
    """A request the simulator received: function code, 0-based address, values written."""

    function_code: int
    address: int
    values: tuple[int, ...] = ()

    @property
    def is_write(self) -> bool:
        """Whether the request writes registers."""
        return self.function_code in _WRITE_CODES


class TurntableSimulator:
    """A Modbus TCP turntable on 127.0.0.1 with a motion model.

    Parameters
    ----------
    port
        TCP port; 0 picks a free one (read :attr:`port` after :meth:`start`).
    clock
        Time source of the motion model.
    register_map
        Register layout; the driver's defaults when omitted.
    device_id
        Modbus unit id the simulator answers to.
    speed_deg_s, accel_deg_s2, settle_s
        Motion model: default speed, acceleration, settle time before in-position.
    travel_deg
        Hardware travel: targets beyond ±travel answer exception 3.
    home_speed_deg_s
        Speed of homing moves.
    position_deg
        Where the arm starts.
    framer
        ``FramerType.SOCKET`` (Modbus TCP) or ``FramerType.RTU`` (RTU frames over TCP, which a
        serial client reaches as ``socket://127.0.0.1:N``: the RTU driver's test transport).
    """

    def __init__(
        self,
        *,
        port: int = 0,
        clock: Clock | None = None,
        register_map: RegisterMap | None = None,
        device_id: int = 1,
        speed_deg_s: float = 20.0,
        accel_deg_s2: float = 40.0,
        settle_s: float = 0.1,
        travel_deg: float = 200.0,
        home_speed_deg_s: float = 30.0,
        position_deg: float = 0.0,
        framer: FramerType = FramerType.SOCKET,
    ) -> None:
        self.map = register_map or RegisterMap()
        self.clock = clock or RealClock()
        self.device_id = device_id
        self.framer = framer
        self.host = "127.0.0.1"
        self.port = port
        cpd = self.map.counts_per_degree
        self.axis = MotionAxis(
            self.clock,
            speed=speed_deg_s * cpd,
            accel=accel_deg_s2 * cpd,
            settle_s=settle_s,
            position=position_deg * cpd,
        )
        self.travel_counts = travel_deg * cpd
        self.home_speed = home_speed_deg_s * cpd
        self.requests: list[Request] = []
        self.connections = 0
        self._lock = threading.Lock()
        self._silent = False
        self._fail: tuple[int, int] | None = None  # (exception code, remaining requests)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: ModbusTcpServer | None = None
        self._thread: threading.Thread | None = None
        self._image: list[int] = []
        self._first, count = self.map.block()
        self._registers = count

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> TurntableSimulator:
        """Start serving in a thread; returns once the port is listening."""
        if self._thread is not None:
            return self
        ready = threading.Event()
        failure: list[BaseException] = []
        self._thread = threading.Thread(
            target=self._run, args=(ready, failure), name="turntable-sim", daemon=True
        )
        self._thread.start()
        ready.wait(10)
        if failure:
            self._thread.join(5)
            self._thread = None
            raise failure[0]
        return self

    def stop(self) -> None:
        """Shut the server down and join its thread (idempotent)."""
        thread, loop, server = self._thread, self._loop, self._server
        if thread is None:
            return
        if loop is not None and server is not None and loop.is_running():
            with contextlib.suppress(RuntimeError, TimeoutError):
                asyncio.run_coroutine_threadsafe(server.shutdown(), loop).result(5)
        thread.join(10)
        self._thread = None

    def __enter__(self) -> TurntableSimulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` the server listens on."""
        return self.host, self.port

    # -- fault hooks --------------------------------------------------------------------------
    def set_silent(self, silent: bool = True) -> None:
        """Stop answering (requests are read and ignored, so clients time out)."""
        with self._lock:
            self._silent = silent

    def fail_requests(self, code: int | None, count: int = 1_000_000) -> None:
        """Answer the next ``count`` requests with exception ``code`` (``None`` ends it)."""
        with self._lock:
            self._fail = None if code is None else (int(code), count)

    def raise_alarm(self, code: int = 1) -> None:
        """Latch an alarm with ``code``; motion stops dead."""
        self.axis.raise_alarm(code)

    def drop_connections(self) -> None:
        """Close every client connection from the server side (a cable pulled)."""
        loop, server = self._loop, self._server
        if loop is None or server is None:
            return

        async def drop() -> None:
            for conn in list(server.active_connections.values()):
                conn.close()

        asyncio.run_coroutine_threadsafe(drop(), loop).result(5)

    def writes(self) -> list[Request]:
        """Write requests received so far (including refused ones)."""
        with self._lock:
            return [r for r in self.requests if r.is_write]

    def registers(self) -> list[int]:
        """A snapshot of the register block as a client would read it now (after start)."""
        if self._server is None:
            raise RuntimeError("the simulator is not running")
        with self._lock:
            regs = self._image
            self._refresh(regs)
            return list(regs[: self._registers])

    # -- server -------------------------------------------------------------------------------
    def _device(self) -> SimDevice:
        m = self.map
        entries = [
            SimData(m.address("target"), count=2, datatype=DataType.REGISTERS),
            SimData(m.address("actual"), count=2, datatype=DataType.REGISTERS, readonly=True),
            SimData(
                m.address("speed"),
                values=round(10 * m.speed_units_per_degree_s),
                datatype=DataType.REGISTERS,
            ),
            SimData(m.address("command"), datatype=DataType.REGISTERS),
            SimData(m.address("status"), datatype=DataType.REGISTERS, readonly=True),
            SimData(m.address("alarm_code"), datatype=DataType.REGISTERS, readonly=True),
        ]
        return SimDevice(id=self.device_id, simdata=entries, action=self._action)

    def _run(self, ready: threading.Event, failure: list[BaseException]) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve(ready))
        except BaseException as err:  # surfaced to start(); the thread must not die silently
            failure.append(err)
        finally:
            ready.set()
            pending = [t for t in asyncio.all_tasks(loop) if not t.done()]
            for task in pending:
                task.cancel()
            if pending:
                loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()
            self._loop = None
            self._server = None

    async def _serve(self, ready: threading.Event) -> None:
        device = self._device()
        # The register image is the server's own list; keep a handle for snapshots.
        server = ModbusTcpServer(
            device,
            address=(self.host, self.port),
            framer=self.framer,
            trace_pdu=self._trace_pdu,
            trace_packet=self._trace_packet,
            trace_connect=self._trace_connect,
        )
        self._server = server
        self._image = server.context.devices[self.device_id].block["x"][2]  # type: ignore[union-attr]
        await server.serve_forever(background=True)
        self.port = server.transport.sockets[0].getsockname()[1]  # type: ignore[attr-defined]
        ready.set()
        with contextlib.suppress(asyncio.CancelledError):
            await server.serving
        server.close()
        await asyncio.sleep(0)  # let transports finish closing inside the loop

    def _trace_pdu(self, sending: bool, pdu: ModbusPDU) -> ModbusPDU:
        if not sending:
            values = tuple(pdu.registers) if pdu.function_code in _WRITE_CODES else ()
            with self._lock:
                self.requests.append(Request(pdu.function_code, pdu.address, values))
        return pdu

    def _trace_packet(self, sending: bool, packet: bytes) -> bytes:
        # Silence drops replies at the wire, so the client sees a real timeout.
        if sending and self._silent:
            return b""
        return packet

    def _trace_connect(self, connected: bool) -> None:
        if connected:
            with self._lock:
                self.connections += 1

    async def _action(
        self,
        function_code: int,
        start: int,
        address: int,
        count: int,
        regs: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        with self._lock:
            if self._silent:
                if set_values is not None:  # a hung drive: the write has no effect
                    set_values[:] = regs[address - start : address - start + count]
                return None
            if self._fail is not None:
                code, left = self._fail
                self._fail = (code, left - 1) if left > 1 else None
                return ExcCodes(code)
            if set_values is not None:
                image = list(regs)
                image[address - start : address - start + count] = [int(v) for v in set_values]
                cmd = self.map.address("command")
                if address <= cmd < address + count:
                    result = self._command(int(set_values[cmd - address]), image, start)
                    if result is not None:
                        return result
            self._refresh(regs, start)
            return None

    def _command(self, code: int, image: list[int], start: int) -> ExcCodes | None:
        m, c = self.map, self.map.commands
        if code == 0:  # some masters clear the command register: accept as a no-op
            return None
        if code == c.stop:
            self.axis.stop()
        elif code == c.reset:
            self.axis.reset_alarm()
        elif code in (c.move, c.home):
            if self.axis.alarm:
                return ExcCodes.DEVICE_FAILURE
            if code == c.home:
                self.axis.home(self.home_speed)
                return None
            t = m.address("target") - start
            target = registers_to_int32(image[t : t + 2], m.word_order)
            speed_raw = image[m.address("speed") - start]
            if abs(target) > self.travel_counts or speed_raw == 0:
                return ExcCodes.ILLEGAL_VALUE
            speed = speed_raw / m.speed_units_per_degree_s * m.counts_per_degree
            self.axis.move(target, speed)
        else:
            return ExcCodes.ILLEGAL_VALUE
        return None

    def _refresh(self, regs: list[int], start: int | None = None) -> None:
        """Write the model's state into the register image."""
        m, b = self.map, self.map.bits
        start = self._first if start is None else start
        a = m.address("actual") - start
        regs[a : a + 2] = int32_to_registers(round(self.axis.position()), m.word_order)
        status = (
            (self.axis.moving() << b.moving)
            | (self.axis.in_position() << b.in_position)
            | (self.axis.homed << b.homed)
            | (self.axis.alarm << b.alarm)
        )
        regs[m.address("status") - start] = status
        regs[m.address("alarm_code") - start] = self.axis.alarm_code & 0xFFFF
