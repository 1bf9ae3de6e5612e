"""Simulators and drivers wired together over real sockets and ptys, on a shared fake clock."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from devices.clock import FakeClock
from devices.modbus_transport import ModbusTransport
from devices.modbus_turntable import ModbusTurntable
from devices.protocols import SoftLimits
from devices.sim.stage import StageSimulator
from devices.sim.turntable import TurntableSimulator
from devices.zaber_stage import ZaberStage

# Short I/O timeouts keep the silent-device tests well under a second each.
IO_TIMEOUT = 0.15


@pytest.fixture
def clock() -> FakeClock:
    """One fake clock shared by simulator and driver: moves take no wall time."""
    return FakeClock()


@pytest.fixture
def turntable_sim(clock: FakeClock) -> Iterator[TurntableSimulator]:
    with TurntableSimulator(clock=clock) as sim:
        yield sim


@pytest.fixture
def turntable(turntable_sim: TurntableSimulator, clock: FakeClock) -> Iterator[ModbusTurntable]:
    transport = ModbusTransport.tcp(*turntable_sim.address, timeout=IO_TIMEOUT, retries=1)
    axis = ModbusTurntable(transport, limits=SoftLimits(-170.0, 170.0), clock=clock, poll_s=0.05)
    axis.connect()
    yield axis
    axis.close()


@pytest.fixture
def stage_sim(clock: FakeClock) -> Iterator[StageSimulator]:
    with StageSimulator(clock=clock, pty=True) as sim:
        yield sim


@pytest.fixture(params=["socket", "pty"])
def stage(request, stage_sim: StageSimulator, clock: FakeClock) -> Iterator[ZaberStage]:
    """The Zaber driver over TCP (``socket://``) and over a pty: the same code on both."""
    url = stage_sim.url if request.param == "socket" else stage_sim.pty_path
    axis = ZaberStage(
        url,
        limits=SoftLimits(0.0, 90.0),
        microsteps_per_mm=20000.0,
        clock=clock,
        timeout_s=IO_TIMEOUT,
        retries=1,
    )
    axis.connect()
    yield axis
    axis.close()
