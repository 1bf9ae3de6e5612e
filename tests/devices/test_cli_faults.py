"""``brdflab device`` on a rig file whose simulators break mid-move, stop, reset an alarm.

Each fault lands while the CLI's driver waits on a move (:func:`tests.live_rig.on_driver_sleep`,
the simulators on a frozen clock so the move never ends by itself): the error is one
``brdflab: error:`` line with no traceback, the exit status is non-zero, and the axis was
sent stop (the simulator saw it) and the command said so.
"""

from __future__ import annotations

import json

import pytest

from app.cli.main import main
from devices.clock import FakeClock
from devices.modbus_map import Commands, RegisterMap
from devices.sim.stage import StageSimulator
from devices.sim.turntable import TurntableSimulator

from ..live_rig import on_driver_sleep, rig_file, stage_keys, stop_writes, turntable_keys


@pytest.fixture
def turntable_sim():
    with TurntableSimulator(clock=FakeClock()) as sim:  # frozen: a move never ends
        yield sim


@pytest.fixture
def stage_sim():
    with StageSimulator(clock=FakeClock(), pty=True, port=None) as sim:
        yield sim


@pytest.fixture
def rig(tmp_path, turntable_sim, stage_sim):
    return rig_file(
        tmp_path / "rig.toml",
        turntable=turntable_keys(turntable_sim),
        stage=stage_keys(stage_sim.pty_path),
    )


def cli(capsys, *args):
    """Exit status and stderr lines of ``brdflab ARGS``."""
    capsys.readouterr()
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return code, [line for line in err.splitlines() if line.strip()]


def test_stage_unplugged_mid_move_is_one_line_and_a_non_zero_exit(
    capsys, monkeypatch, rig, stage_sim
):
    on_driver_sleep(monkeypatch)(stage_sim.unplug)
    code, lines = cli(capsys, "device", "stage", "move", "--to", 40, "--rig", rig)
    assert code == 2, lines
    assert "/1 1 move abs 800000" in stage_sim.received  # the move was under way
    *notes, error = lines
    assert error.startswith(f"brdflab: error: stage: link to {stage_sim.pty_path} failed: ")
    assert "Input/output error; then cannot open" in error
    assert notes == [notes[0]] and notes[0].startswith("brdflab: could not send stop to the stage")


def test_turntable_server_gone_mid_move_is_one_line_and_a_non_zero_exit(
    capsys, monkeypatch, rig, turntable_sim
):
    on_driver_sleep(monkeypatch)(turntable_sim.stop)
    code, lines = cli(capsys, "device", "turntable", "move", "--to", 90, "--rig", rig)
    assert code == 2, lines
    *notes, error = lines
    assert error.startswith("brdflab: error: turntable: link to 127.0.0.1:")
    assert "reconnect(s) failed" in error
    assert len(notes) == 1 and "could not send stop to the turntable" in notes[0]


def test_an_alarm_mid_move_stops_the_turntable_and_says_so(capsys, monkeypatch, rig, turntable_sim):
    on_driver_sleep(monkeypatch)(lambda: turntable_sim.raise_alarm(17))
    code, lines = cli(capsys, "device", "turntable", "move", "--to", 90, "--rig", rig)
    assert code == 2
    assert lines == [
        "brdflab: sent stop to the turntable",
        "brdflab: error: turntable: drive alarm 17 at 0 deg; clear the cause, then reset the alarm",
    ]
    assert stop_writes(turntable_sim) == 1


def test_a_move_timeout_stops_the_stage_and_says_so(capsys, rig, stage_sim):
    code, lines = cli(
        capsys, "device", "stage", "move", "--to", 40, "--rig", rig, "--timeout", 0.05
    )
    assert code == 2
    assert lines[0] == "brdflab: sent stop to the stage"
    assert lines[1].startswith("brdflab: error: stage: move to 40 mm not finished after 0.05 s")
    assert stage_sim.received[-1] == "/1 stop"


@pytest.mark.parametrize("role", ["turntable", "stage"])
def test_ctrl_c_mid_move_stops_the_axis_and_says_so(
    capsys, monkeypatch, rig, role, turntable_sim, stage_sim
):
    def interrupt():
        raise KeyboardInterrupt

    on_driver_sleep(monkeypatch)(interrupt)
    code, lines = cli(capsys, "device", role, "move", "--to", 30, "--rig", rig)
    assert code == 130
    assert lines == [f"brdflab: sent stop to the {role}", "brdflab: error: interrupted"]
    if role == "turntable":
        assert stop_writes(turntable_sim) == 1
    else:
        assert stage_sim.received[-1] == "/1 stop"


def test_a_refused_move_sends_nothing_not_even_stop(capsys, rig, turntable_sim):
    code, lines = cli(capsys, "device", "turntable", "move", "--to", 170.0004, "--rig", rig)
    assert code == 2 and len(lines) == 1
    assert "target 170.0004 deg is outside the soft limits [-170, 170] deg" in lines[0]
    assert turntable_sim.writes() == []


def test_reset_clears_a_drive_alarm(capsys, rig, turntable_sim):
    turntable_sim.raise_alarm(17)
    capsys.readouterr()
    assert main(["device", "turntable", "reset", "--rig", str(rig), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["alarm_reset"] == 17 and not res["alarm"] and res["alarm_code"] is None
    assert not turntable_sim.axis.alarm
    cmd = turntable_sim.map.address("command")
    assert [r.values for r in turntable_sim.writes() if r.address == cmd] == [(4,)]
    assert main(["device", "turntable", "reset", "--rig", str(rig)]) == 0
    assert "turntable: no alarm was set" in capsys.readouterr().out


def test_reset_writes_the_code_the_rig_file_names(capsys, tmp_path):
    rmap = RegisterMap(commands=Commands(reset=9))
    with TurntableSimulator(clock=FakeClock(), register_map=rmap) as sim:
        keys = turntable_keys(sim, map={"commands": {"reset": 9}})
        rig = rig_file(tmp_path / "rig.toml", turntable=keys)
        sim.raise_alarm(5)
        code, lines = cli(capsys, "device", "turntable", "reset", "--rig", rig)
        assert code == 0 and not sim.axis.alarm, lines
        assert (6, 5, (9,)) in [(r.function_code, r.address, r.values) for r in sim.writes()]


def test_reset_that_leaves_the_alarm_set_fails(capsys, rig, turntable_sim, monkeypatch):
    turntable_sim.raise_alarm(3)
    monkeypatch.setattr(turntable_sim.axis, "reset_alarm", lambda: None)  # the cause persists
    code, lines = cli(capsys, "device", "turntable", "reset", "--rig", rig)
    assert code == 2
    assert lines == [
        "brdflab: error: turntable: alarm 3 is still set after the reset command; clear its "
        "cause (or check map.commands.reset in the rig file) and reset again"
    ]


def test_reset_of_an_axis_without_one_is_a_clear_error(capsys, rig):
    code, lines = cli(capsys, "device", "stage", "reset", "--rig", rig)
    assert code == 2
    assert lines == [
        "brdflab: error: reset: the stage's driver (zaber) has no alarm reset; clear the "
        "fault on the device"
    ]
