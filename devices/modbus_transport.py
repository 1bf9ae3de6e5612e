"""Register reads and writes over pymodbus, with timeouts, bounded retries and reconnects.

This layer knows nothing of turntables: it moves 16-bit words and turns every pymodbus
failure into a :class:`~devices.errors.DeviceError` that names the register and the cause.
The driver above it (:mod:`devices.modbus_turntable`) holds the device logic; it tells the
transport how the rig file numbers the registers (:attr:`ModbusTransport.base`,
:attr:`ModbusTransport.names`), so that messages name a register as the operator wrote it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping

from pymodbus import FramerType
from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusException, ModbusIOException

from .errors import (
    DeviceConnectionError,
    DeviceError,
    DeviceRejectedError,
    DeviceTimeoutError,
    TermiosError,
)

EXCEPTION_NAMES = {
    1: "illegal function",
    2: "illegal data address",
    3: "illegal data value",
    4: "device failure",
    5: "acknowledge",
    6: "device busy",
    7: "negative acknowledge",
    8: "memory parity error",
    10: "gateway path unavailable",
    11: "gateway target failed to respond",
}


class ModbusTransport:
    """A pymodbus sync client plus the error policy every driver wants.

    Parameters
    ----------
    client
        A ``ModbusTcpClient`` or ``ModbusSerialClient`` (not connected yet).
    device_id
        Modbus unit id.
    name
        Label for messages (``"turntable"``).
    reconnects
        How many times a call reconnects after the link drops before it gives up.
    on_reconnect
        Called after a successful reconnect, before the call is retried; the driver
        re-reads state there (the drive may have moved while the link was down).

    Attributes
    ----------
    base
        Added to a protocol address to give the register number messages use (the rig
        file's ``map.base``: 40001 for a manual's 4xxxx numbers).
    names
        Protocol address -> (name, width in registers) of the mapped registers; a request
        for exactly one of them is named (``target``) in messages.
    """

    def __init__(
        self,
        client: ModbusTcpClient | ModbusSerialClient,
        *,
        device_id: int = 1,
        name: str = "modbus",
        reconnects: int = 2,
        on_reconnect: Callable[[], None] | None = None,
    ) -> None:
        self.client = client
        self.device_id = device_id
        self.name = name
        self.max_reconnects = reconnects
        self.on_reconnect = on_reconnect
        self.reconnect_count = 0
        self.base = 0
        self.names: Mapping[int, tuple[str, int]] = {}
        self._in_reconnect = False
        self._lock = threading.RLock()  # one request at a time; stop() from another thread waits

    @classmethod
    def tcp(cls, host: str, port: int, *, timeout: float, retries: int, **kw) -> ModbusTransport:
        """A transport over Modbus TCP."""
        client = ModbusTcpClient(host, port=port, timeout=timeout, retries=retries)
        return cls(client, **kw)

    @classmethod
    def rtu(
        cls,
        port: str,
        *,
        baudrate: int,
        parity: str,
        stopbits: int,
        bytesize: int,
        timeout: float,
        retries: int,
        **kw,
    ) -> ModbusTransport:
        """A transport over Modbus RTU on a serial line (``port`` may be a pyserial URL)."""
        client = ModbusSerialClient(
            port,
            framer=FramerType.RTU,
            baudrate=baudrate,
            parity=parity,
            stopbits=stopbits,
            bytesize=bytesize,
            timeout=timeout,
            retries=retries,
        )
        return cls(client, **kw)

    @property
    def where(self) -> str:
        """Human-readable address of the device."""
        p = self.client.comm_params
        return f"{p.host}:{p.port}" if p.host and p.port else str(p.host or p.port)

    # -- link ---------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the link or raise :class:`DeviceConnectionError`."""
        with self._lock:
            if not self.client.connect():
                raise DeviceConnectionError(f"{self.name}: cannot connect to {self.where}")

    def close(self) -> None:
        """Close the link (idempotent)."""
        with self._lock:
            self.client.close()

    # -- registers ----------------------------------------------------------------------------
    def registers(self, address: int, count: int = 1) -> str:
        """How messages name ``count`` registers from protocol ``address``: as the rig file
        numbers them (``registers 40101-40102``), then the map's name for them and, when the
        numbering is not the protocol's, the protocol address (``target, protocol address
        100``)."""
        first = address + self.base
        text = f"register {first}" if count == 1 else f"registers {first}-{first + count - 1}"
        notes = []
        name, width = self.names.get(address, ("", 0))
        if name and width == count:
            notes.append(name)
        if self.base:
            last = address + count - 1
            notes.append(
                f"protocol address {address}"
                if count == 1
                else f"protocol addresses {address}-{last}"
            )
        return f"{text} ({', '.join(notes)})" if notes else text

    def read(self, address: int, count: int = 1) -> list[int]:
        """Read ``count`` holding registers from 0-based ``address``."""
        where = self.registers(address, count)
        rr = self._call(
            f"read {where}",
            lambda: self.client.read_holding_registers(
                address, count=count, device_id=self.device_id
            ),
        )
        if len(rr.registers) != count:
            raise DeviceError(
                f"{self.name}: asked for {where}, got {len(rr.registers)} register(s)"
            )
        return list(rr.registers)

    def write(self, address: int, values: list[int]) -> None:
        """Write holding registers from 0-based ``address`` (function 6 for one, 16 for more)."""
        what = f"write {values} to {self.registers(address, len(values))}"
        if len(values) == 1:
            self._call(
                what,
                lambda: self.client.write_register(address, values[0], device_id=self.device_id),
            )
        else:
            self._call(
                what, lambda: self.client.write_registers(address, values, device_id=self.device_id)
            )

    def _call(self, what: str, request: Callable[[], object]):
        with self._lock:
            attempt = 0
            while True:
                try:
                    response = request()
                except ModbusIOException as err:
                    # pymodbus already retried `retries` times: the device is silent.
                    raise DeviceTimeoutError(
                        f"{self.name}: no answer from {self.where} to {what} "
                        f"(timeout {self.client.comm_params.timeout_connect:g} s, "
                        f"{self.client.retries + 1} tries)"
                    ) from err
                except (ConnectionException, OSError, TermiosError) as err:
                    # TermiosError: a serial adapter unplugged under pyserial (RTU).
                    attempt += 1
                    self._reconnect(what, attempt, err)
                    continue
                except ModbusException as err:
                    raise DeviceError(f"{self.name}: {what} failed: {err}") from err
                if response.isError():
                    code = getattr(response, "exception_code", None)
                    reason = EXCEPTION_NAMES.get(code, "unknown exception")
                    raise DeviceRejectedError(
                        f"{self.name}: device at {self.where} refused to {what}: "
                        f"Modbus exception {code} ({reason})",
                        reason=reason,
                    )
                return response

    def _reconnect(self, what: str, attempt: int, cause: BaseException) -> None:
        if attempt > self.max_reconnects:
            raise DeviceConnectionError(
                f"{self.name}: link to {self.where} lost during {what}; "
                f"{self.max_reconnects} reconnect(s) failed"
            ) from cause
        self.client.close()
        if not self.client.connect():
            return  # the next loop turn fails again and counts another attempt
        self.reconnect_count += 1
        if self.on_reconnect is not None and not self._in_reconnect:
            self._in_reconnect = True
            try:
                self.on_reconnect()
            finally:
                self._in_reconnect = False
