"""What the pages share: the connected rig, the chosen plan, the tables, the session folder.

One :class:`AppState` per window; pages read it and listen to its signals instead of
reaching into each other.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from PySide6.QtCore import QObject, Signal

from core.brdf import TabulatedBrdf
from core.plans import Plan

from ..rig_link import RigLink


class AppState(QObject):
    """Shared state; setters emit the matching ``*_changed`` signal."""

    rig_changed = Signal()
    plan_changed = Signal()
    measured_changed = Signal()
    reconstruction_changed = Signal()
    session_changed = Signal()
    calibration_changed = Signal()
    #: (level, text): "info", "warning" or "error"; the window shows it in the status bar.
    message = Signal(str, str)

    def __init__(
        self, *, rig_source: str = "sim", plan_folder: str | None = None, clock: Any = None
    ) -> None:
        super().__init__()
        self.rig_source = rig_source
        self.plan_folder = plan_folder
        #: For the rig's drivers and simulators (None: real time; a FakeClock for the demo).
        self.clock = clock
        self.rig: RigLink | None = None
        self.plan: Plan | None = None
        self.measured: TabulatedBrdf | None = None
        self.reconstruction: TabulatedBrdf | None = None
        #: The reference table loaded on the Reconstruct page (metrics, the report's too).
        self.reference: TabulatedBrdf | None = None
        self.session: Path | None = None
        self.session_info: dict[str, Any] = {}
        #: The accepted rig calibration (a ``core.acquisition.calibration.files.RigCalibration``):
        #: the Plan page plans with its bench, the Scan page hands it to ``open_scan``.
        self.calibration: Any = None
        #: The window's QSettings (pages remember things per rig there); None in bare tests.
        self.settings: Any = None

    def set_rig(self, rig: RigLink | None) -> None:
        self.rig = rig
        self.rig_changed.emit()

    def set_plan(self, plan: Plan | None) -> None:
        self.plan = plan
        self.plan_changed.emit()

    def set_measured(self, table: TabulatedBrdf | None) -> None:
        self.measured = table
        self.measured_changed.emit()

    def set_reconstruction(self, table: TabulatedBrdf | None) -> None:
        self.reconstruction = table
        self.reconstruction_changed.emit()

    def set_session(self, path: Path | None, info: dict[str, Any] | None = None) -> None:
        self.session = path
        self.session_info = info or {}
        self.session_changed.emit()

    def set_calibration(self, calibration: Any) -> None:
        self.calibration = calibration
        self.calibration_changed.emit()

    def rig_config(self) -> Any:
        """The connected rig's config, else None (the caller loads ``rig_source`` itself)."""
        rig = self.rig
        return rig.config if rig is not None and rig.config is not None else None

    def say(self, text: str, level: str = "info") -> None:
        self.message.emit(level, text)
