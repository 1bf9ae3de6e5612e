"""The connected rig: its devices, and for ``sim`` the in-process simulators behind them.

Plain Python (no Qt): the GUI's worker threads connect, poll and close it, and the scan
runner (:mod:`app.scan_runner`) builds its devices with it. The simulated rig is started as
``brdflab device --rig sim`` does (:func:`devices.sim.rig.start_simulators`): real protocol
servers on free local ports, with the rig's settings pointed at them.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from dataclasses import asdict
from pathlib import Path
from typing import Any

from devices.config import AXIS_ROLES, RigConfig, load_rig
from devices.protocols import AxisStatus, Clock
from devices.sim.rig import start_simulators, stop_simulators


class RigLink:
    """Devices of one rig, built from a rig file or ``"sim"``.

    Attributes
    ----------
    source
        What was asked for: ``"sim"`` or a rig file path.
    config
        The loaded rig (ports rewritten to the simulators' for ``sim``).
    axes
        Role -> connected axis driver (``turntable``, ``stage`` when the rig has one).
    camera
        The connected camera, or None.

    Parameters
    ----------
    source : str or Path
        ``"sim"`` or a rig file.
    config : RigConfig, keyword-only
        Use this (already loaded, perhaps with changed settings) instead of reading
        ``source`` again.
    clock : Clock, keyword-only
        Given to the drivers and, for ``sim``, the simulators: a
        :class:`devices.clock.FakeClock` makes simulated motion take no wall time.
    """

    def __init__(
        self, source: str | Path, *, config: RigConfig | None = None, clock: Clock | None = None
    ) -> None:
        self.source = str(source)
        self._given = config
        self.clock = clock
        self.config: RigConfig | None = None
        self.axes: dict[str, Any] = {}
        self.camera: Any = None
        self._sims: list[Any] = []
        self._lock = threading.Lock()  # connect / close from different workers, one at a time

    @property
    def simulated(self) -> bool:
        return self.source == "sim"

    @property
    def connected(self) -> bool:
        return bool(self.axes)

    def connect(self) -> RigLink:
        """Load the rig, start simulators for ``sim``, build and connect every device.

        On any failure everything already started is closed again before the error goes on.
        """
        # The drivers turn every pymodbus failure into one clear error; its log is noise.
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
        with self._lock:
            try:
                config = self._given or load_rig(self.source)
                if self.simulated:
                    config, self._sims = start_simulators(config, clock=self.clock)
                self.config = config
                for role in AXIS_ROLES:
                    if role in config.roles:
                        axis = config.build(role, clock=self.clock)
                        self.axes[role] = axis
                        axis.connect()
                camera = config.build("camera", clock=self.clock)
                self.camera = camera
                camera.connect()
                self._link_camera()
            except BaseException:
                self._close_locked()
                raise
        return self

    def _link_camera(self) -> None:
        # The simulated camera renders the light at the arm's actual angle, and the sphere
        # the sample changer has in view: wire it to the drivers like the scan does.
        link = getattr(self.camera, "link", None)
        if link is None or "turntable" not in self.axes:
            return
        kwargs: dict[str, Any] = {"arm_angle": self.axes["turntable"].position}
        geo = self.config.geometry if self.config else None
        stage = self.axes.get("stage")
        if stage is not None and geo is not None and geo.stage_sample_mm is not None:
            from devices.cameras.sim_camera import stage_view

            kwargs["view"] = stage_view(
                stage.position,
                sample_mm=geo.stage_sample_mm,
                reference_mm=geo.stage_reference_mm
                if geo.stage_reference_mm is not None
                else geo.stage_sample_mm,
            )
        link(**kwargs)

    # -- reads and commands (any thread; the drivers serialise their own I/O) ---------------
    def status(self) -> dict[str, dict[str, Any]]:
        """Role -> status fields (or ``{"error": text}``) of every axis."""
        out: dict[str, dict[str, Any]] = {}
        for role, axis in list(self.axes.items()):
            try:
                st: AxisStatus = axis.status()
                out[role] = {**asdict(st), "units": axis.units}
            except Exception as err:  # one silent device must not hide the others' status
                out[role] = {"error": str(err), "units": getattr(axis, "units", "")}
        return out

    def stop_all(self) -> list[str]:
        """Stop every axis; errors (as text) of those whose stop failed. Never raises."""
        errors = []
        for role, axis in list(self.axes.items()):
            try:
                axis.stop()
            except Exception as err:  # keep stopping the others
                errors.append(f"{role}: {err}")
        return errors

    def close(self) -> None:
        """Stop motion, close devices, stop simulators (idempotent)."""
        with self._lock:
            self._close_locked()

    def _close_locked(self) -> None:
        for axis in self.axes.values():
            with contextlib.suppress(Exception):
                axis.stop()
        devices = [*self.axes.values(), self.camera]
        for dev in devices:
            if dev is not None:
                with contextlib.suppress(Exception):
                    dev.close()
        self.axes.clear()
        self.camera = None
        stop_simulators(self._sims)
