"""A perturbed simulated rig for calibration tests: the true bench differs from the rig file."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from core.acquisition.protocols import ScanDevices
from devices.cameras.sensor import SensorModel
from devices.cameras.sim_camera import stage_view
from devices.clock import FakeClock
from devices.config import load_rig
from devices.sim.turntable import TurntableSimulator

#: What the simulated camera really renders (``[camera]`` truth keys of the sim driver).
TRUTH = {
    "true_arm_zero_offset_deg": 1.5,
    "true_arm_tilt_deg": [0.5, -0.8],
    "true_sphere_offset_mm": [1.0, -0.6, 4.0],
}
#: The sim rig's bracket.
LADDER = (0.001, 0.004, 0.016, 0.064, 0.25)
SAMPLE_MM, REFERENCE_MM = 0.0, 90.0


class FakeStage:
    """The sample changer: moves at once (a LinearAxis enough for the procedures)."""

    def __init__(self) -> None:
        self.at = SAMPLE_MM
        self.moves: list[float] = []

    def move_to(self, target: float, *, timeout: float | None = None) -> None:
        self.at = float(target)
        self.moves.append(self.at)

    def position(self) -> float:
        return self.at


@contextlib.contextmanager
def perturbed_devices(
    *, truth: dict | None = None, quiet: bool = False, material: str | None = None
) -> Iterator[ScanDevices]:
    """Connected turntable (simulator on a fake clock), stage and camera of a perturbed sim."""
    clock = FakeClock()
    settings = dict(TRUTH if truth is None else truth)
    if material is not None:
        settings["material"] = material
    rig = load_rig("sim-small").with_settings("camera", **settings)
    with TurntableSimulator(port=0, clock=clock) as tt:
        rig = rig.with_settings("turntable", host="127.0.0.1", port=tt.port)
        turntable = rig.build("turntable", clock=clock)
        camera = rig.build("camera")
        if quiet:
            camera.sensor = SensorModel(gain_e_per_dn=1e4, read_noise_e=0.0)
        stage = FakeStage()
        turntable.connect()
        camera.link(
            arm_angle=turntable.position,
            view=stage_view(stage.position, sample_mm=SAMPLE_MM, reference_mm=REFERENCE_MM),
        )
        camera.connect()
        try:
            yield ScanDevices(turntable=turntable, camera=camera, stage=stage)
        finally:
            turntable.close()
            camera.close()
