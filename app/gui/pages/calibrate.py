"""Calibrate: the geometry the scan will use. Until calibration lands in core, the nominal
geometry of the rig file, shown so the operator can check it."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel

from .base import Page


class CalibratePage(Page):
    title = "2 · Calibrate"

    def __init__(self, state, pool, parent=None) -> None:
        super().__init__(state, pool, parent)
        self.details = QLabel()
        self.details.setTextFormat(Qt.TextFormat.RichText)
        self.details.setAlignment(Qt.AlignmentFlag.AlignTop)
        self.details.setWordWrap(True)
        self.body.addWidget(self.details, 1)
        state.rig_changed.connect(self.on_shown)
        self.on_shown()

    def on_shown(self) -> None:
        rig = self.state.rig
        if rig is None or rig.config is None:
            self.details.setText("")
            self.set_header("Connect a rig on the <b>Rig</b> page first.")
            return
        g = rig.config.geometry
        cam = g.camera
        rows = [
            ("sphere diameter", f"{g.sphere_diameter_mm:g} mm"),
            ("camera distance", f"{g.camera_distance_mm:g} mm"),
            ("light-arm radius", f"{g.light_arm_radius_mm:g} mm"),
            ("light-arm axis", ", ".join(f"{v:.3f}" for v in g.light_arm_axis)),
            ("camera", f"{cam.width}×{cam.height} px, f = {cam.fx:g}, {cam.fy:g} px"),
            ("principal point", f"{cam.cx:g}, {cam.cy:g} px"),
            ("exposure ladder", ", ".join(f"{t:g}" for t in g.exposure_ladder_s) + " s"),
            ("reference albedo", f"{g.reference_albedo:g}"),
        ]
        table = "".join(f"<tr><td>{k}</td><td><b>{v}</b></td></tr>" for k, v in rows)
        self.details.setText(
            f"<h3>Nominal geometry of {rig.config.name}</h3><table>{table}</table>"
        )
        self.set_header(
            "The camera, sphere and light calibration (ChArUco board, sphere outline, highlight) "
            "is not in this build yet: scans use the <b>nominal geometry</b> of the rig file, "
            "below. Check it, then go on to <b>Plan</b>.",
            "done",
        )
