"""Start the simulators behind a rig's axes in-process and point the rig's settings at them.

``--rig sim`` (the CLI's ``device`` and ``scan`` commands, the GUI's Rig page) runs the
simulated rig without ``brdflab sim`` servers: each axis role gets its simulator on a free
local port, speaking the real protocol, and the returned :class:`RigConfig` has the drivers'
host and port rewritten to reach it. One function, so every caller starts them alike.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from ..config import RigConfig
from ..protocols import Clock


def start_simulators(
    config: RigConfig, *, clock: Clock | None = None
) -> tuple[RigConfig, list[Any]]:
    """Start a turntable (and, if the rig has one, a stage) simulator on free ports.

    Parameters
    ----------
    config : RigConfig
        The simulated rig (``load_rig("sim")``).
    clock : Clock, keyword-only
        Shared by the simulators and (when the caller builds the drivers with it) the
        drivers: a :class:`devices.clock.FakeClock` makes every move take no wall time.

    Returns
    -------
    config : RigConfig
        The rig with its axis settings pointed at the simulators.
    simulators : list
        Running simulators; give them to :func:`stop_simulators` (last started, first
        stopped). On a failure the ones already started are stopped before the error goes on.
    """
    from .stage import StageSimulator
    from .turntable import TurntableSimulator

    sims: list[Any] = []
    try:
        tt = TurntableSimulator(port=0, clock=clock).start()
        sims.append(tt)
        config = config.with_settings("turntable", host="127.0.0.1", port=tt.port)
        if "stage" in config.roles:
            st = StageSimulator(port=0, clock=clock).start()
            sims.append(st)
            config = config.with_settings("stage", port=st.url)
    except BaseException:
        stop_simulators(sims)
        raise
    return config, sims


def stop_simulators(sims: list[Any]) -> None:
    """Stop simulators started by :func:`start_simulators` (never raises; empties the list)."""
    for sim in reversed(sims):
        with contextlib.suppress(Exception):
            sim.stop()
    sims.clear()


@contextlib.contextmanager
def simulated(config: RigConfig, *, clock: Clock | None = None) -> Iterator[RigConfig]:
    """:func:`start_simulators` as a context manager: the simulators stop on exit."""
    config, sims = start_simulators(config, clock=clock)
    try:
        yield config
    finally:
        stop_simulators(sims)
