"""A rig file whose axes are simulators the test runs, so ``--rig FILE`` meets its faults.

The CLI builds its drivers on the wall clock (``--rig FILE`` has no ``--instant``); the
simulators run on a clock the test holds: a frozen :class:`~devices.clock.FakeClock` (a move
never ends, so a fault lands mid-move) or :class:`FastClock` (moves end in milliseconds).
:func:`on_driver_sleep` runs a fault the first time a driver waits between polls of a move
it started: deterministic, with no thread racing the command.
"""

from __future__ import annotations

import json
import threading
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from devices import modbus_turntable, zaber_stage
from devices.clock import RealClock
from devices.config import builtin_rig
from devices.sim.turntable import TurntableSimulator


class FastClock:
    """Simulator time running ``rate`` times faster than the wall, until :meth:`freeze`."""

    def __init__(self, rate: float = 100.0) -> None:
        self.rate = rate
        self._t0 = time.monotonic()
        self._frozen: float | None = None

    def monotonic(self) -> float:
        frozen = self._frozen
        return frozen if frozen is not None else (time.monotonic() - self._t0) * self.rate

    def sleep(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds) / self.rate)

    def freeze(self) -> None:
        """Stop time: a move under way never ends."""
        self._frozen = self.monotonic()


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string takes JSON's escapes
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML for {v!r}")


def dumps(data: dict[str, Any], prefix: str = "") -> str:
    """Plain data (tables, strings, numbers, lists) as TOML."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{prefix}{k}]", dumps(v, f"{prefix}{k}.")]
    return "\n".join(lines)


def rig_file(path: Path, **changes: dict[str, Any]) -> Path:
    """The shipped sim rig with some tables' keys changed (``turntable={"port": N}``;
    ``geometry={"stage_sample_mm": 10.0}``), written to ``path``."""
    data = tomllib.loads(builtin_rig("sim-small").read_text(encoding="utf-8"))
    for table, keys in changes.items():
        data[table].update(keys)
    path.write_text(dumps(data) + "\n", encoding="utf-8")
    return path


def turntable_keys(sim: TurntableSimulator, **more: Any) -> dict[str, Any]:
    """``[turntable]`` keys reaching ``sim`` quickly: short timeouts, one reconnect."""
    return {
        "host": sim.host,
        "port": sim.port,
        "timeout_s": 0.3,
        "retries": 0,
        "reconnects": 1,
        "poll_s": 0.01,
        **more,
    }


def stage_keys(port: str, **more: Any) -> dict[str, Any]:
    """``[stage]`` keys reaching a stage simulator at ``port`` (a pty path) quickly."""
    return {"port": port, "timeout_s": 0.2, "retries": 1, "poll_s": 0.01, **more}


def on_driver_sleep(monkeypatch) -> Callable[[Callable[[], None]], None]:
    """Give the drivers the CLI builds a wall clock that runs ``fault()`` (once, first come
    first served) the first time a driver sleeps between polls of a move; returns the
    function that queues a fault."""
    faults: list[Callable[[], None]] = []
    lock = threading.Lock()

    class FaultClock(RealClock):
        def sleep(self, seconds: float) -> None:
            with lock:
                fault = faults.pop(0) if faults else None
            if fault is not None:
                fault()
            super().sleep(seconds)

    for module in (modbus_turntable, zaber_stage):
        monkeypatch.setattr(module, "RealClock", FaultClock)
    return faults.append


class FaultyTurntable(TurntableSimulator):
    """A turntable simulator that runs ``on_move[n]()`` (in its server thread) when the n-th
    move command arrives, after starting that move."""

    def __init__(self, **kw: Any) -> None:
        super().__init__(**kw)
        self.on_move: dict[int, Callable[[], None]] = {}
        self.moves = 0

    def _command(self, code, image, start):
        result = super()._command(code, image, start)
        if code == self.map.commands.move and result is None:
            self.moves += 1
            hook = self.on_move.get(self.moves)
            if hook is not None:
                hook()
        return result


def stop_writes(sim: TurntableSimulator) -> int:
    """How many stop commands reached the turntable simulator."""
    cmd, stop = sim.map.address("command"), sim.map.commands.stop
    return sum(1 for r in sim.writes() if r.address == cmd and r.values == (stop,))
