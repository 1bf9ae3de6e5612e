"""Command round-trip latency of each device protocol over loopback, median and p99.

Run: ``.venv/bin/python benchmarks/bench_devices.py``. Each row is one request/reply through
the real driver stack to the in-process simulator (its server thread shares this process's
GIL, so a real device on a LAN or a serial line is slower, not faster). Prints; asserts nothing.
"""

from __future__ import annotations

import logging
import statistics
import time
from collections.abc import Callable

from pymodbus import FramerType

from devices.clock import FakeClock
from devices.modbus_transport import ModbusTransport
from devices.modbus_turntable import ModbusTurntable
from devices.protocols import SoftLimits
from devices.sim.stage import StageSimulator
from devices.sim.turntable import TurntableSimulator
from devices.zaber_stage import ZaberStage

N = 2000


def measure(fn: Callable[[], object], n: int = N) -> tuple[float, float]:
    """Median and 99th percentile of ``fn``'s wall time, in microseconds."""
    for _ in range(50):  # warm up: connections, caches, the first asyncio turns
        fn()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e6)
    times.sort()
    return statistics.median(times), times[int(0.99 * len(times)) - 1]


def row(name: str, fn: Callable[[], object], n: int = N) -> None:
    med, p99 = measure(fn, n)
    print(f"| {name} | {med:8.0f} µs | {p99:8.0f} µs | {n} |")


def main() -> None:
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    clock = FakeClock()
    print("| round trip | median | p99 | n |")
    print("| --- | --- | --- | --- |")
    with TurntableSimulator(clock=clock) as sim:
        axis = ModbusTurntable(
            ModbusTransport.tcp(*sim.address, timeout=1.0, retries=0),
            limits=SoftLimits(-170, 170),
            clock=clock,
        )
        with axis:
            row("Modbus TCP: read 2 registers (position)", axis.position)
            row("Modbus TCP: read 8 registers (status)", axis.status)
            row("Modbus TCP: write 1 register (stop)", axis.stop)
    with TurntableSimulator(clock=clock, framer=FramerType.RTU) as sim:
        transport = ModbusTransport.rtu(
            f"socket://127.0.0.1:{sim.port}",
            baudrate=115200,
            parity="N",
            stopbits=1,
            bytesize=8,
            timeout=1.0,
            retries=0,
        )
        axis = ModbusTurntable(transport, limits=SoftLimits(-170, 170), clock=clock)
        with axis:
            row("Modbus RTU over socket://: read 8 registers (status)", axis.status, 300)
    with StageSimulator(clock=clock, pty=True) as sim:
        for label, url in (("socket://", sim.url), ("pty", sim.pty_path)):
            stage = ZaberStage(
                url, limits=SoftLimits(0, 90), microsteps_per_mm=20000, clock=clock, timeout_s=1.0
            )
            with stage:
                row(f"Zaber ASCII over {label}: get pos", stage.position)


if __name__ == "__main__":
    main()
