"""The simulated rig wired for scan tests: a Modbus turntable simulator on a fake clock."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from core.acquisition.bench import Bench
from core.acquisition.hdr import binned_camera
from core.acquisition.protocols import ScanDevices
from devices.cameras.sensor import SensorModel
from devices.clock import FakeClock
from devices.config import load_rig
from devices.sim.turntable import TurntableSimulator

#: A short bracket that covers the simulated gold GGX sphere (white saturates at 0.25 s).
EXPOSURES = (0.002, 0.016, 0.128)


@contextlib.contextmanager
def sim_devices(
    *, material: str = "ggx(roughness=0.2,fresnel=gold)", quiet: bool = True, seed: int = 0
) -> Iterator[ScanDevices]:
    """Connected turntable and camera of the ``sim`` rig; the simulator stops on exit.

    ``quiet`` swaps the sensor for one with negligible noise (huge full well, no read
    noise), so that two scans of the same angles give the same bins up to quantisation.
    """
    clock = FakeClock()
    rig = load_rig("sim-small")
    with TurntableSimulator(port=0, clock=clock) as tt:
        rig = rig.with_settings("turntable", host="127.0.0.1", port=tt.port)
        turntable = rig.build("turntable", clock=clock)
        camera = rig.build("camera")
        camera.material = material
        camera.seed = seed
        if quiet:
            camera.sensor = SensorModel(gain_e_per_dn=1e4, read_noise_e=0.0)
        turntable.connect()
        camera.link(arm_angle=turntable.position)
        camera.connect()
        try:
            yield ScanDevices(turntable=turntable, camera=camera)
        finally:
            turntable.close()
            camera.close()


def sim_bench() -> Bench:
    return load_rig("sim-small").geometry.bench()


def binned(bench: Bench) -> Bench:
    return Bench(binned_camera(bench.camera), bench.sphere, bench.arm)
