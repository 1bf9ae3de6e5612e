"""``brdflab sim turntable|stage [--port N] [--pty]``: run a simulator until Ctrl-C."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

from core.errors import ConfigError

# Ports the shipped sim rig (resources/rigs/sim.toml) expects.
DEFAULT_PORTS = {"turntable": 5020, "stage": 5021}


def register(sub):
    p = sub.add_parser("sim", help="run a device simulator (Modbus TCP turntable, Zaber stage)")
    p.add_argument("device", choices=("turntable", "stage"), help="which simulator")
    p.add_argument(
        "--port",
        type=int,
        default=None,
        help="TCP port on 127.0.0.1 (default 5020 turntable, 5021 stage; 0 = any)",
    )
    p.add_argument("--pty", action="store_true", help="stage only: also serve on a pseudo-terminal")
    p.set_defaults(func=run)
    return p


def start(device: str, port: int | None, pty: bool):
    """Start the simulator for ``device`` (real clock) and return it."""
    from devices.sim.stage import StageSimulator
    from devices.sim.turntable import TurntableSimulator

    port = DEFAULT_PORTS[device] if port is None else port
    if not 0 <= port <= 65535:
        raise ConfigError(f"--port: expected 0..65535, got {port}")
    try:
        if device == "turntable":
            if pty:
                raise ConfigError("--pty: the turntable simulator speaks Modbus TCP only")
            return TurntableSimulator(port=port).start()
        return StageSimulator(port=port, pty=pty).start()
    except OSError as err:
        raise ConfigError(
            f"--port {port}: cannot listen on 127.0.0.1:{port}: {err.strerror or err}"
        ) from err


def serve(args, out, wait: Callable[[], None]) -> dict:
    """Start, report the address, block in ``wait`` until it returns or Ctrl-C, then stop."""
    sim = start(args.device, args.port, args.pty)
    try:
        info: dict = {"device": args.device, "host": "127.0.0.1", "port": sim.port}
        if args.device == "turntable":
            info["url"] = f"modbus-tcp://127.0.0.1:{sim.port}"
            out.say(f"turntable simulator (Modbus TCP, unit 1) on 127.0.0.1:{sim.port}")
        else:
            info["url"] = sim.url
            out.say(f"stage simulator (Zaber ASCII) on {sim.url}")
            if sim.pty_path:
                info["pty"] = sim.pty_path
                out.say(f"  and on the pty {sim.pty_path}")
        out.say("Ctrl-C to stop")
        if out.json_mode:  # stdout gets one JSON document at exit; the address is needed now
            print(f"listening on {info['url']}", file=out.err, flush=True)
        try:
            wait()
        except KeyboardInterrupt:
            out.say("stopped")
        return info
    finally:
        sim.stop()


def _wait_for_signal() -> None:
    """Block until Ctrl-C or SIGTERM (a service manager's stop), both as KeyboardInterrupt."""

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        threading.Event().wait()
    finally:
        signal.signal(signal.SIGTERM, previous)


def run(args, out) -> dict:
    return serve(args, out, _wait_for_signal)
