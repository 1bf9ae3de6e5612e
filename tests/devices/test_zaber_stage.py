"""The Zaber ASCII driver against the simulator, over ``socket://`` and over a pty."""

from __future__ import annotations

import time

import pytest

from devices.errors import (
    DeviceAlarmError,
    DeviceConnectionError,
    DeviceRejectedError,
    DeviceTimeoutError,
    MoveStoppedError,
    ProtocolError,
    SoftLimitError,
)
from devices.protocols import LinearAxis, SoftLimits
from devices.zaber_ascii import command_line, parse_reply
from devices.zaber_stage import ZaberStage

from .conftest import IO_TIMEOUT


def test_parse_reply_fields():
    r = parse_reply(b"@01 1 OK IDLE -- 20000\r\n")
    assert (r.device, r.axis, r.ok, r.busy, r.flag, r.data) == (1, 1, True, False, "--", "20000")
    r = parse_reply("@02 0 RJ BUSY WR BADCOMMAND")
    assert not r.ok and r.busy and r.data == "BADCOMMAND" and not r.fault
    assert parse_reply("@01 1 OK IDLE FS 0").fault
    assert command_line(1, "move abs 5", axis=1) == b"/1 1 move abs 5\n"
    assert command_line(1, "") == b"/1\n"


@pytest.mark.parametrize("line", [b"@0#1 OK", b"", b"@01 1 MAYBE IDLE -- 0", b"\xff\xfe"])
def test_parse_reply_rejects_garbage(line):
    with pytest.raises(ProtocolError, match="garbled"):
        parse_reply(line)


def test_checksum_verified():
    body = "01 1 OK IDLE -- 0"
    good = (-sum(body.encode())) & 0xFF
    assert parse_reply(f"@{body}:{good:02X}").data == "0"
    with pytest.raises(ProtocolError, match="checksum"):
        parse_reply(f"@{body}:{(good + 1) & 0xFF:02X}")


def test_satisfies_linear_axis(stage):
    assert isinstance(stage, LinearAxis)


def test_move_sends_exact_lines_and_polls_until_idle(stage, stage_sim, clock):
    stage.sent.clear()
    st = stage.move_to(25.0)
    assert st.position == pytest.approx(25.0) and not st.moving and st.in_position
    # One status check, the move in microsteps, then polling until IDLE.
    assert stage.sent[:2] == [b"/1 1 get pos\n", b"/1 1 move abs 500000\n"]
    assert set(stage.sent[2:]) == {b"/1 1 get pos\n"} and len(stage.sent) > 3
    assert "/1 1 move abs 500000" in stage_sim.received
    assert clock.monotonic() > 2.5  # 25 mm at 10 mm/s happened on the fake clock


def test_home_and_homed_flag(stage, stage_sim):
    assert not stage.status().homed  # the sim starts without a reference: flag WR
    st = stage.home()
    assert st.homed and st.position == 0.0
    assert b"/1 home\n" in stage.sent


def test_soft_limit_refused_before_anything_is_sent(stage, stage_sim):
    n = len(stage_sim.received)
    with pytest.raises(SoftLimitError, match=r"stage: target 91 mm is outside .*\[0, 90\]"):
        stage.move_to(91.0)
    assert stage_sim.received[n:] == []


def test_rejection_names_the_reason(stage):
    with pytest.raises(DeviceRejectedError, match="rejected '/1 1 fly': BADCOMMAND") as err:
        stage.command("fly", axis=1)
    assert err.value.reason == "BADCOMMAND"
    with pytest.raises(DeviceRejectedError, match="BADDATA"):
        stage.command("move abs 123456789", axis=1)  # beyond the device's travel
    with pytest.raises(DeviceRejectedError, match="BADAXIS"):
        stage.command("get pos", axis=4)


def test_garbled_reply_is_retried(stage, stage_sim):
    stage_sim.garble_next(1)
    assert stage.position() == 0.0


def test_persistent_garble_gives_clear_error(stage, stage_sim):
    stage_sim.garble_next(10)
    with pytest.raises(ProtocolError, match=r"garbled reply .* '/1 1 get pos' \(2 tries\)"):
        stage.position()


def test_silent_device_times_out_in_bounded_time(stage, stage_sim):
    stage_sim.set_silent()
    t0 = time.perf_counter()
    with pytest.raises(DeviceTimeoutError, match=r"no reply .* within 0.15 s \(2 tries\)"):
        stage.position()
    assert time.perf_counter() - t0 < 2 * IO_TIMEOUT + 0.5
    stage_sim.set_silent(False)
    assert stage.position() == 0.0


def test_stop_during_move(stage, stage_sim, clock):
    stage.start_move(80.0)
    clock.advance(2.0)
    stage.stop()
    assert stage.sent[-1] == b"/1 stop\n"
    with pytest.raises(MoveStoppedError, match="short of 80 mm"):
        stage.wait()
    assert 5.0 < stage.position() < 80.0


def test_fault_flag_is_an_alarm(stage, stage_sim, clock):
    stage.start_move(50.0)
    clock.advance(1.0)
    stage_sim.raise_fault("FS")
    with pytest.raises(DeviceAlarmError, match="fault FS") as err:
        stage.wait()
    assert err.value.code == "FS"
    stage.stop()  # stop still goes through while faulted
    stage_sim.clear_fault()
    assert stage.move_to(5.0).position == pytest.approx(5.0)


def test_stalled_move_times_out(stage, stage_sim, clock):
    stage.start_move(50.0)
    clock.advance(0.1)
    stage_sim.axis.stall()
    with pytest.raises(DeviceTimeoutError, match="not finished after 2 s"):
        stage.wait(timeout=2.0)


def test_tcp_drop_mid_move_reopens_and_rereads(stage_sim, clock):
    axis = ZaberStage(
        stage_sim.url,
        limits=SoftLimits(0, 90),
        microsteps_per_mm=20000.0,
        clock=clock,
        timeout_s=IO_TIMEOUT,
        retries=2,
    )
    with axis:
        axis.start_move(40.0)
        clock.advance(1.0)
        stage_sim.drop_connections()
        n = len(axis.sent)
        st = axis.wait()
        assert st.position == pytest.approx(40.0)
        assert axis.reconnect_count == 1
        # After reopening, the stage goes on by re-reading the position: polls only, no resend.
        assert set(axis.sent[n:]) == {b"/1 1 get pos\n"}


def test_info_and_alert_lines_are_skipped(stage_sim, clock):
    axis = ZaberStage(
        stage_sim.pty_path,
        limits=SoftLimits(0, 90),
        microsteps_per_mm=20000.0,
        clock=clock,
        timeout_s=IO_TIMEOUT,
    )
    with axis:
        stage_sim.prefix_next("#01 1 some info\r\n!01 1 IDLE --\r\n")
        assert axis.position() == 0.0


def test_stage_unplugged_mid_move_is_a_device_error(stage_sim, clock):
    """The pty's other end closes (an adapter pulled): termios.error (EIO) from pyserial's
    reset_input_buffer must surface as the driver's DeviceConnectionError, and so must the
    stop that follows and the reopen that fails."""
    axis = ZaberStage(
        stage_sim.pty_path,
        limits=SoftLimits(0, 90),
        microsteps_per_mm=20000.0,
        clock=clock,
        timeout_s=IO_TIMEOUT,
        retries=1,
    )
    axis.connect()
    try:
        axis.start_move(40.0)
        clock.advance(1.0)
        assert axis.status().moving
        stage_sim.unplug()
        with pytest.raises(
            DeviceConnectionError,
            match=r"^stage: link to /dev/\S+ failed: \[Errno 5\] Input/output error; "
            r"then cannot open /dev/\S+: .* \(2 tries\)$",
        ):
            axis.wait()
        with pytest.raises(DeviceConnectionError, match="cannot open"):
            axis.stop()
    finally:
        axis.close()
