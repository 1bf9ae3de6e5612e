"""The Modbus turntable driver against the pymodbus simulator over real TCP sockets."""

from __future__ import annotations

import threading
import time

import pytest

from devices.errors import (
    DeviceAlarmError,
    DeviceConnectionError,
    DeviceError,
    DeviceRejectedError,
    DeviceTimeoutError,
    MoveStoppedError,
    SoftLimitError,
)
from devices.modbus_map import RegisterMap, int32_to_registers, registers_to_int32
from devices.modbus_transport import ModbusTransport
from devices.modbus_turntable import ModbusTurntable, from_rtu_settings
from devices.protocols import RotaryAxis, SoftLimits
from devices.sim.turntable import TurntableSimulator

from .conftest import IO_TIMEOUT


def writes(sim: TurntableSimulator) -> list[tuple[int, int, tuple[int, ...]]]:
    return [(r.function_code, r.address, r.values) for r in sim.writes()]


def test_satisfies_rotary_axis(turntable):
    assert isinstance(turntable, RotaryAxis)


@pytest.mark.parametrize("order", ["big", "little"])
def test_int32_word_order_round_trip(order):
    for value in (0, 1, -1, 9000, -17000, 2**31 - 1, -(2**31)):
        assert registers_to_int32(int32_to_registers(value, order), order) == value
    assert int32_to_registers(-2, "big") == [0xFFFF, 0xFFFE]
    assert int32_to_registers(0x12345678, "little") == [0x5678, 0x1234]


def test_move_writes_target_speed_command_in_that_order(turntable, turntable_sim, clock):
    st = turntable.move_to(90.0)
    assert st.position == pytest.approx(90.0) and st.in_position and not st.moving
    # 90.00 degrees = 9000 counts, high word first; 20 deg/s = 200 in 0.1 deg/s; command 1.
    assert writes(turntable_sim) == [(16, 0, (0, 9000)), (6, 4, (200,)), (6, 5, (1,))]
    assert clock.monotonic() == pytest.approx(5.15, abs=0.1)  # 4.5 s + ramps + settle, not slept


def test_negative_target_is_twos_complement(turntable, turntable_sim):
    turntable.move_to(-12.34)
    assert writes(turntable_sim)[0] == (16, 0, (0xFFFF, 0x10000 - 1234))
    assert turntable.position() == pytest.approx(-12.34)


def test_soft_limit_refused_before_anything_is_sent(turntable, turntable_sim):
    before = len(turntable_sim.requests)
    with pytest.raises(SoftLimitError, match=r"turntable: target 171 deg .*nothing was sent"):
        turntable.move_to(171.0)
    assert turntable_sim.requests[before:] == []  # not even a status read
    assert turntable_sim.writes() == []


def test_write_to_read_only_register_maps_exception_2(turntable):
    with pytest.raises(DeviceRejectedError, match=r"exception 2 \(illegal data address\)"):
        turntable.transport.write(turntable.map.address("actual"), [0, 5])


def test_unknown_command_maps_exception_3(turntable):
    with pytest.raises(DeviceRejectedError, match=r"exception 3 \(illegal data value\)") as err:
        turntable.transport.write(turntable.map.address("command"), [99])
    assert err.value.reason == "illegal data value"


def test_device_exception_on_any_request(turntable, turntable_sim):
    turntable_sim.fail_requests(4, count=1)
    with pytest.raises(DeviceRejectedError, match="exception 4"):
        turntable.status()
    assert turntable.status().position == 0.0  # one failure only


def test_silent_device_times_out_in_bounded_time(turntable, turntable_sim):
    turntable_sim.set_silent()
    t0 = time.perf_counter()
    with pytest.raises(DeviceTimeoutError, match=r"no answer .* \(timeout 0.15 s, 2 tries\)"):
        turntable.status()
    assert time.perf_counter() - t0 < 4 * IO_TIMEOUT + 0.5
    turntable_sim.set_silent(False)
    assert turntable.status().position == 0.0


def test_silent_device_ignores_writes(turntable, turntable_sim):
    turntable_sim.set_silent()
    with pytest.raises(DeviceTimeoutError):
        turntable.start_move(10.0)
    turntable_sim.set_silent(False)
    assert not turntable.status().moving


def test_drop_mid_move_reconnects_and_rereads_position(turntable, turntable_sim, clock):
    turntable.start_move(100.0)
    clock.advance(2.0)
    turntable_sim.drop_connections()
    reads_before = len(turntable_sim.requests)
    st = turntable.wait()
    assert st.position == pytest.approx(100.0)
    assert turntable.transport.reconnect_count == 1
    assert turntable_sim.connections == 2
    # The first request after reconnecting is the position re-read (function 3 at 2, 2 words).
    after = turntable_sim.requests[reads_before:]
    assert (after[0].function_code, after[0].address) == (3, turntable.map.address("actual"))


def test_server_gone_gives_connection_error(clock):
    sim = TurntableSimulator(clock=clock).start()
    transport = ModbusTransport.tcp(*sim.address, timeout=IO_TIMEOUT, retries=0, reconnects=1)
    axis = ModbusTurntable(transport, limits=SoftLimits(-10, 10), clock=clock)
    axis.connect()
    sim.stop()
    with pytest.raises(DeviceConnectionError, match="reconnect"):
        axis.status()
    axis.close()
    with pytest.raises(DeviceConnectionError, match="cannot connect"):
        axis.connect()


def test_alarm_bit_raises_with_code(turntable, turntable_sim, clock):
    turntable.start_move(60.0)
    clock.advance(1.0)
    turntable_sim.raise_alarm(17)
    with pytest.raises(DeviceAlarmError, match="drive alarm 17") as err:
        turntable.wait()
    assert err.value.code == 17
    n = len(turntable_sim.writes())
    with pytest.raises(DeviceAlarmError):
        turntable.move_to(10.0)  # refused: nothing written while the alarm is latched
    assert len(turntable_sim.writes()) == n
    assert not turntable.reset_alarm().alarm
    assert turntable.move_to(10.0).position == pytest.approx(10.0)


def test_alarm_reset_waits_for_a_drive_that_clears_it_a_cycle_later(turntable, turntable_sim):
    turntable_sim.raise_alarm(17)
    turntable_sim.axis.reset_delay_s = 0.2  # a real drive clears the latch a scan cycle later
    assert not turntable.reset_alarm().alarm
    turntable_sim.raise_alarm(5)
    turntable_sim.axis.reset_delay_s = 10.0  # a cause that persists: the latch stays
    st = turntable.reset_alarm()
    assert st.alarm and st.alarm_code == 5


def test_stop_during_move(turntable, turntable_sim, clock):
    turntable.start_move(150.0)
    clock.advance(2.0)
    turntable.stop()
    assert writes(turntable_sim)[-1] == (6, 5, (2,))
    with pytest.raises(MoveStoppedError, match="short of 150 deg"):
        turntable.wait()
    st = turntable.status()
    assert 10.0 < st.position < 150.0 and not st.moving


def test_stop_from_another_thread_ends_a_wait():
    """Real clock: a worker waits on a long move, the main thread stops it."""
    sim = TurntableSimulator().start()
    transport = ModbusTransport.tcp(*sim.address, timeout=1.0, retries=1)
    axis = ModbusTurntable(transport, limits=SoftLimits(-170, 170), poll_s=0.005)
    axis.connect()
    result: list[BaseException] = []

    def worker() -> None:
        try:
            axis.move_to(170.0)
        except BaseException as err:
            result.append(err)

    t = threading.Thread(target=worker)
    t.start()
    time.sleep(0.05)
    axis.stop()
    t.join(5)
    axis.close()
    sim.stop()
    assert not t.is_alive()
    assert result and isinstance(result[0], MoveStoppedError)


def test_stop_works_while_in_alarm(turntable, turntable_sim):
    turntable_sim.raise_alarm(3)
    turntable.stop()  # no alarm check before stop
    assert writes(turntable_sim)[-1] == (6, 5, (2,))


def test_stalled_move_times_out(turntable, turntable_sim, clock):
    turntable.start_move(20.0)
    clock.advance(0.2)
    turntable_sim.axis.stall()
    with pytest.raises(DeviceTimeoutError, match="move to 20 deg not finished after 3 s"):
        turntable.wait(timeout=3.0)


def test_home(turntable, turntable_sim, clock):
    turntable.move_to(30.0)
    st = turntable.home()
    assert st.homed and st.position == 0.0
    assert writes(turntable_sim)[-1] == (6, 5, (3,))


def test_custom_map_little_endian_4xxxx_numbering(clock):
    rmap = RegisterMap(
        base=40001,
        word_order="little",
        target=40101,
        actual=40103,
        speed=40110,
        command=40111,
        status=40112,
        alarm_code=40113,
        counts_per_degree=1000.0,
    )
    with TurntableSimulator(clock=clock, register_map=rmap) as sim:
        transport = ModbusTransport.tcp(*sim.address, timeout=IO_TIMEOUT, retries=1)
        axis = ModbusTurntable(
            transport, register_map=rmap, limits=SoftLimits(-90, 90), clock=clock
        )
        with axis:
            assert axis.move_to(-1.5).position == pytest.approx(-1.5)
        # -1500 counts, low word first, at protocol address 100.
        assert writes(sim)[0] == (16, 100, (0x10000 - 1500, 0xFFFF))


def test_rtu_driver_over_socket_url(clock):
    """Driver ``modbus-rtu``: RTU frames through pyserial's socket:// to an RTU-framed sim."""
    from pymodbus import FramerType

    from devices.settings import Section

    with TurntableSimulator(clock=clock, framer=FramerType.RTU) as sim:
        sec = Section(
            {"port": f"socket://127.0.0.1:{sim.port}", "baudrate": 115200, "timeout_s": IO_TIMEOUT},
            file="rig.toml",
            path="turntable",
        )
        axis = from_rtu_settings(sec, limits=SoftLimits(-90, 90), clock=clock)
        with axis:
            assert axis.move_to(5.0).position == pytest.approx(5.0)
        assert writes(sim)[:1] == [(16, 0, (0, 500))]


def test_drive_that_ignores_the_move_is_caught_after_the_grace(
    turntable, turntable_sim, clock, monkeypatch
):
    monkeypatch.setattr(turntable_sim, "_command", lambda code, image, start: None)
    t0 = clock.monotonic()
    with pytest.raises(DeviceError, match="move ended at 0 deg, 10 deg from the target"):
        turntable.move_to(10.0)
    assert clock.monotonic() - t0 >= turntable.start_grace_s


def test_simulator_register_image_follows_the_model(turntable, turntable_sim):
    turntable.move_to(-1.0)
    regs = turntable_sim.registers()
    assert regs[2:4] == [0xFFFF, 0x10000 - 100]  # actual = -100 counts
    assert regs[6] == 0b0010  # in position, not moving, not homed, no alarm


def test_errors_name_the_rig_files_register_numbers_with_a_base(clock):
    """With ``base = 40001`` the rig file says 40103 for the actual position; messages must
    say that number (the protocol address, 102, only in brackets)."""
    rmap = RegisterMap(
        base=40001,
        target=40101,
        actual=40103,
        speed=40110,
        command=40111,
        status=40112,
        alarm_code=40113,
    )
    with TurntableSimulator(clock=clock, register_map=rmap) as sim:
        transport = ModbusTransport.tcp(*sim.address, timeout=IO_TIMEOUT, retries=0)
        axis = ModbusTurntable(transport, register_map=rmap, limits=SoftLimits(-9, 9), clock=clock)
        with axis:
            with pytest.raises(
                DeviceRejectedError,
                match=r"refused to write \[0, 5\] to registers 40103-40104 "
                r"\(actual, protocol addresses 102-103\): Modbus exception 2",
            ):
                transport.write(rmap.address("actual"), [0, 5])
            sim.fail_requests(4, count=1)
            with pytest.raises(
                DeviceRejectedError,
                match=r"refused to write \[1\] to register 40111 \(command, protocol address 110\)",
            ):
                transport.write(rmap.address("command"), [1])
            sim.set_silent()
            with pytest.raises(
                DeviceTimeoutError,
                match=r"to read registers 40101-40104 \(protocol addresses 100-103\)",
            ):
                axis.status()
            sim.set_silent(False)


def test_errors_with_the_default_map_name_the_register_without_a_protocol_address(turntable):
    with pytest.raises(DeviceRejectedError, match=r"to registers 2-3 \(actual\): Modbus") as err:
        turntable.transport.write(turntable.map.address("actual"), [0, 5])
    assert "protocol address" not in str(err.value)


@pytest.mark.parametrize(
    ("target", "shown"),
    [
        (170.0004, r"target 170.0004 deg .* \[-170, 170\] deg \(0.0004 deg above the upper"),
        (-170.25, r"target -170.25 deg .* \(0.25 deg below the lower limit\)"),
        (171.0, r"target 171 deg .* \(1 deg above the upper limit\); nothing was sent"),
    ],
)
def test_soft_limit_message_shows_the_digits_that_make_it_true(turntable, target, shown):
    with pytest.raises(SoftLimitError, match=shown):
        turntable.move_to(target)
