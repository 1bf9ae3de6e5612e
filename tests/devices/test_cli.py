"""``brdflab device`` and ``brdflab sim`` through their ``run`` functions."""

from __future__ import annotations

import argparse
import io
import json
import threading

import pytest

from app.cli import cmd_device, cmd_sim
from app.cli.output import Output
from core.errors import ConfigError
from devices.errors import SoftLimitError
from devices.protocols import SoftLimits
from devices.zaber_stage import ZaberStage


def parse(module, argv):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    module.register(sub).add_argument("--json", action="store_true")
    return parser.parse_args(argv)


def test_device_status_and_move_on_sim_rig():
    out = Output(json_mode=True, stream=io.StringIO())
    r = cmd_device.run(
        parse(cmd_device, ["device", "turntable", "status", "--rig", "sim-small"]), out
    )
    assert r["position"] == 0.0 and r["units"] == "deg" and r["driver"] == "modbus-tcp"
    r = cmd_device.run(parse(cmd_device, ["device", "stage", "move", "--to", "0.5"]), out)
    assert r["position"] == pytest.approx(0.5) and r["in_position"]
    json.dumps(r)


@pytest.mark.parametrize("rig", ["sim", "sim-small"])
def test_every_shipped_simulated_rig_runs_its_simulators_in_process(rig):
    out = Output(json_mode=True, stream=io.StringIO())
    args = parse(cmd_device, ["device", "turntable", "move", "--to", "3", "--rig", rig])
    r = cmd_device.run(args, out)
    assert r["position"] == pytest.approx(3.0) and r["in_position"]


def test_device_move_refuses_beyond_limits_and_needs_to():
    out = Output(stream=io.StringIO())
    with pytest.raises(SoftLimitError):
        cmd_device.run(parse(cmd_device, ["device", "turntable", "move", "--to", "500"]), out)
    with pytest.raises(ConfigError, match="--to is required"):
        cmd_device.run(parse(cmd_device, ["device", "turntable", "move"]), out)


def test_sim_command_serves_until_told_to_stop():
    stream = io.StringIO()
    out = Output(stream=stream)
    args = parse(cmd_sim, ["sim", "stage", "--port", "0", "--pty"])
    served = threading.Event()
    seen: dict = {}

    def wait() -> None:
        # While serving: a real client talks to it, then we "press Ctrl-C".
        url = stream.getvalue().split(" on ")[1].split()[0]
        axis = ZaberStage(url, limits=SoftLimits(0, 10), microsteps_per_mm=20000, timeout_s=0.5)
        with axis:
            seen["pos"] = axis.position()
        served.set()
        raise KeyboardInterrupt

    info = cmd_sim.serve(args, out, wait)
    assert served.is_set() and seen["pos"] == 0.0
    assert info["pty"].startswith("/dev/") and info["url"].startswith("socket://127.0.0.1:")
    with pytest.raises(ConfigError, match="Modbus TCP only"):
        cmd_sim.start("turntable", 0, True)
