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
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from core.errors import ConfigError
from devices.config import AXIS_ROLES, RigConfig, is_simulated, load_rig
from devices.errors import DeviceAlarmError
from devices.protocols import AxisStatus, Clock
from devices.sim.rig import start_simulators, stop_simulators


def stop_axes(axes: Mapping[str, Any]) -> dict[str, str | None]:
    """Send stop to every axis: role -> None where it went out, else why it could not.

    Never raises: a failed stop must not keep the others from being stopped, nor hide the
    error that made the caller stop.
    """
    report: dict[str, str | None] = {}
    for role, axis in list(axes.items()):
        try:
            axis.stop()
        except Exception as err:  # keep stopping the others
            text = str(err)
            report[role] = text.removeprefix(f"{role}: ") or type(err).__name__
        else:
            report[role] = None
    return report


def stop_note(report: Mapping[str, str | None]) -> str:
    """One line for the operator on what :func:`stop_axes` did ("" when it stopped nothing).

    ``sent stop to the turntable``; ``could not send stop to the stage (cannot open
    /dev/ttyUSB0): make sure it is not moving``.
    """
    sent = [role for role, why in report.items() if why is None]
    parts = [f"sent stop to the {' and the '.join(sent)}"] if sent else []
    parts += [
        f"could not send stop to the {role} ({why}): make sure it is not moving"
        for role, why in report.items()
        if why is not None
    ]
    return "; ".join(parts)


def reset_alarm(axis: Any, role: str) -> tuple[AxisStatus, int | str | None]:
    """Reset a drive alarm (the driver's ``reset_alarm``, e.g. a Modbus turntable's
    ``map.commands.reset``): the status after it, and the alarm code it cleared (None when
    no alarm was set).

    Raises
    ------
    ConfigError
        The axis's driver has no alarm reset.
    DeviceAlarmError
        The alarm is still set after the reset (its cause persists, or the rig file's
        reset code is not the drive's).
    """
    if not hasattr(axis, "reset_alarm"):
        raise ConfigError(f"the {role}'s driver has no alarm reset; clear the fault on the device")
    before = axis.status()
    st = axis.reset_alarm()
    if st.alarm:
        raise DeviceAlarmError(
            f"{role}: alarm {st.alarm_code} is still set after the reset command; clear its "
            "cause (or check map.commands.reset in the rig file) and reset again",
            code=st.alarm_code,
        )
    return st, before.alarm_code if before.alarm else None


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
        self._live: list[str] = []  # roles whose connect() succeeded
        self._lock = threading.Lock()  # connect / close from different workers, one at a time

    @property
    def simulated(self) -> bool:
        return is_simulated(self.source)

    @property
    def connected(self) -> bool:
        return bool(self.axes)

    @property
    def simulators(self) -> list[Any]:
        """The in-process simulators behind ``sim`` (for their fault hooks); else empty."""
        return list(self._sims)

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
                        self._live.append(role)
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
        return [f"{role}: {why}" for role, why in stop_axes(self.axes).items() if why is not None]

    def close(self) -> dict[str, str | None]:
        """Stop motion, close devices, stop simulators (idempotent).

        Returns what the stop did for each axis that was connected (:func:`stop_axes`;
        empty when nothing was), for a caller to tell the operator (:func:`stop_note`).
        """
        with self._lock:
            return self._close_locked()

    def _close_locked(self) -> dict[str, str | None]:
        # Only the axes that connected: one whose connect() failed would be retried (seconds)
        # for a stop it cannot take, and hold up the error that made the caller close.
        report = stop_axes({r: a for r, a in self.axes.items() if r in self._live})
        self._live = []
        devices = [*self.axes.values(), self.camera]
        for dev in devices:
            if dev is not None:
                with contextlib.suppress(Exception):
                    dev.close()
        self.axes.clear()
        self.camera = None
        stop_simulators(self._sims)
        return report
