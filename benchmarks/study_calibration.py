"""Calibration accuracy on a perturbed simulated rig, and what it does to the bins.

Run: ``.venv/bin/python benchmarks/study_calibration.py [--quiet]``. The sim camera renders a bench
whose arm zero is off by 1.5°, whose arm axis is tilted by (0.5°, −0.8°) and whose sphere sits (1.0,
−0.6, 4.0) mm from the rig file's (``[camera] true_*`` keys). The rig is calibrated
(:func:`core.acquisition.calibration.procedure.calibrate`, through
:func:`app.scan_runner.open_calibration`), a dense 16×16×32 scan of nine arm angles is binned with
that calibration, and the same HDR frames are re-binned (:func:`core.acquisition.rebin.rebin`) with
the nominal bench and with the true one. Prints the fitted values against the truth, and the
relative RMS of each binning against the true-geometry bins and against the tabulated material.
``--quiet`` swaps the sensor for a noise-free one. Asserts nothing; ``tests/core/test_rebin.py``
asserts the same comparison.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from app.rig_link import RigLink
from app.scan_runner import open_calibration
from core import plans
from core.acquisition.calibration.files import RigCalibration
from core.acquisition.protocols import ScanDevices
from core.acquisition.rebin import rebin
from core.acquisition.scan import scan
from core.acquisition.session import Session, measured_table
from core.grid import Grid
from core.materials.models.registry import parse_spec
from core.tabulate import tabulate
from devices.cameras.sensor import SensorModel
from devices.clock import FakeClock
from devices.config import load_rig

ZERO, TILT, OFFSET = 1.5, (0.5, -0.8), (1.0, -0.6, 4.0)
MATERIAL = "ggx(roughness=0.2,fresnel=gold)"
GRID = Grid(16, 16, 32)
ANGLES = (20.0, 35.0, 50.0, 65.0, 80.0, 95.0, 110.0, 125.0, 140.0)


def rel_rms(a: np.ndarray, b: np.ndarray) -> tuple[float, int]:
    m = np.isfinite(a) & np.isfinite(b)
    return float(np.sqrt(np.mean(((a[m] - b[m]) / b[m]) ** 2))), int(m.sum())


def main() -> None:
    quiet = "--quiet" in sys.argv
    config = load_rig("sim").with_settings(
        "camera",
        material=MATERIAL,
        true_arm_zero_offset_deg=ZERO,
        true_arm_tilt_deg=list(TILT),
        true_sphere_offset_mm=list(OFFSET),
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        link = RigLink("sim", config=config, clock=FakeClock()).connect()
        try:
            if quiet:
                link.camera.sensor = SensorModel(gain_e_per_dn=1e4, read_noise_e=0.0)
            truth = link.camera.bench
            responsivity = link.camera.responsivity
            t0 = time.perf_counter()
            with open_calibration(link, root / "work") as run:
                for _ in run:
                    pass
            cal = run.calibration
            seconds = time.perf_counter() - t0
            nominal = config.geometry.bench()
            ladder = config.geometry.exposure_ladder_s
            session = Session.create(
                root / "calibrated",
                bench=nominal,
                plan=plans.dense(GRID),
                angles_deg=ANGLES,
                exposures_s=ladder,
                calibration=cal,
                rig={"name": config.name},
            )
            devices = ScanDevices(link.axes["turntable"], link.camera, link.axes.get("stage"))
            for _ in scan(
                devices,
                session.bench,
                session.plan,
                session,
                calibration=session.calibration,
                exposures=ladder,
            ):
                pass
        finally:
            link.close()
        measured = Session.open(root / "calibrated")
        print(f"sensor: {'noise-free' if quiet else 'sim default (shot + read noise)'}")
        print(f"calibration (9 brackets): {seconds:.1f} s")
        d = np.asarray(cal.sphere_centre_mm) - truth.sphere.centre
        print(f"sphere centre error (mm): x {d[0]:+.3f} y {d[1]:+.3f} z {d[2]:+.3f}")
        print(f"arm zero: {cal.arm_zero_offset_deg:.3f}° (true {ZERO}°)")
        print(f"arm tilt: ({cal.arm_tilt_deg[0]:.3f}°, {cal.arm_tilt_deg[1]:.3f}°) (true {TILT})")
        print(
            "scale / responsivity − 1: "
            + ", ".join(f"{k / responsivity - 1:+.2%}" for k in cal.radiometry.scale)
        )
        print("residuals:", {k: cal.residuals[k] for k in ("outline_px", "arm_deg")})
        common = {"intrinsics": cal.intrinsics, "radiometry": cal.radiometry, "rig": "sim"}
        true_cal = RigCalibration(
            sphere_centre_mm=truth.sphere.centre,
            sphere_radius_mm=truth.sphere.radius,
            arm_zero_offset_deg=ZERO,
            arm_tilt_deg=TILT,
            **common,
        )
        nominal_cal = RigCalibration(
            sphere_centre_mm=nominal.sphere.centre,
            sphere_radius_mm=nominal.sphere.radius,
            **common,
        )
        ideal = measured_table(rebin(measured, true_cal, out=root / "true")).values
        table = tabulate(parse_spec(MATERIAL).eval, GRID, name="gold").values
        for name, values in (
            ("nominal", measured_table(rebin(measured, nominal_cal, out=root / "nom")).values),
            ("calibrated", measured_table(measured).values),
            ("true", ideal),
        ):
            e_ideal, n = rel_rms(values, ideal)
            e_table, _ = rel_rms(values, table)
            print(
                f"{name:>10}: vs true-geometry bins {e_ideal:6.2%} ({n} bins), "
                f"vs tabulated {e_table:6.2%}"
            )


if __name__ == "__main__":
    main()
