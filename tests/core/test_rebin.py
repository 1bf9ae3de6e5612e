"""Re-binning a session with another calibration; the calibrated bench against the nominal one.

One scan of a perturbed simulated rig (quiet sensor, gold GGX) with its calibration, then the
same HDR frames binned again with the nominal bench and with the true one: the calibrated
bins agree with the true-geometry bins to ~2 %, the nominal ones are ~35 % off.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from core import plans
from core.acquisition.calibration.files import RigCalibration
from core.acquisition.calibration.procedure import calibrate, run_calibration
from core.acquisition.rebin import rebin
from core.acquisition.scan import scan
from core.acquisition.session import Session, measured_table
from core.errors import BrdflabError, ConfigError
from core.grid import Grid
from core.materials.models.registry import parse_spec
from core.tabulate import tabulate
from devices.config import load_rig

from ..files import digest
from .calib_rig import LADDER, REFERENCE_MM, SAMPLE_MM, TRUTH, perturbed_devices

GRID = Grid(16, 16, 32)
ANGLES = (20.0, 45.0, 70.0, 95.0, 120.0)
MATERIAL = "ggx(roughness=0.2,fresnel=gold)"


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    """A dense scan of five arm angles on the perturbed rig, binned with its calibration."""
    root = tmp_path_factory.mktemp("rebin")
    nominal = load_rig("sim-small").geometry.bench()
    with perturbed_devices(quiet=True, material=MATERIAL) as dev:
        cal = run_calibration(
            calibrate(
                dev,
                nominal,
                directory=root / "work",
                exposures_s=LADDER,
                albedo=0.99,
                reference_mm=REFERENCE_MM,
                sample_mm=SAMPLE_MM,
            )
        )
        cal = dataclasses.replace(cal, rig="sim-small")
        session = Session.create(
            root / "measured",
            bench=nominal,
            plan=plans.dense(GRID),
            angles_deg=ANGLES,
            exposures_s=LADDER,
            calibration=cal,
            rig={"name": "sim-small"},
            material={"name": "gold", "spec": MATERIAL},
        )
        for _ in scan(
            dev,
            session.bench,
            session.plan,
            session,
            calibration=session.calibration,
            exposures=session.exposures_s,
        ):
            pass
        truth = dev.camera.bench
    true_cal = RigCalibration(
        intrinsics=cal.intrinsics,
        sphere_centre_mm=truth.sphere.centre,
        sphere_radius_mm=truth.sphere.radius,
        arm_zero_offset_deg=TRUTH["true_arm_zero_offset_deg"],
        arm_tilt_deg=TRUTH["true_arm_tilt_deg"],
        radiometry=cal.radiometry,
        rig="sim-small",
    )
    nominal_cal = RigCalibration(
        intrinsics=cal.intrinsics,
        sphere_centre_mm=nominal.sphere.centre,
        sphere_radius_mm=nominal.sphere.radius,
        radiometry=cal.radiometry,
        rig="sim-small",
    )
    return root, Session.open(root / "measured"), true_cal, nominal_cal


def rel_rms(a, b):
    m = np.isfinite(a) & np.isfinite(b)
    return float(np.sqrt(np.mean(((a[m] - b[m]) / b[m]) ** 2))), int(m.sum())


def test_calibrated_bins_are_closer_to_the_truth_than_nominal(scanned):
    root, measured, true_cal, nominal_cal = scanned
    before = digest(measured.folder)
    ideal = measured_table(rebin(measured, true_cal, out=root / "true")).values
    nominal = measured_table(rebin(measured, nominal_cal, out=root / "nominal")).values
    calibrated = measured_table(measured).values
    # Against the same frames binned with the true geometry (the ideal the calibration aims
    # at), relative RMS over the bins both have: measured 2.1 % calibrated, 35 % nominal.
    cal_err, n_cal = rel_rms(calibrated, ideal)
    nom_err, n_nom = rel_rms(nominal, ideal)
    assert cal_err < 0.03 and nom_err > 0.25, (cal_err, nom_err)
    # Against the tabulated material (bin width adds its own error on this coarse grid):
    # measured 18.6 % calibrated, 38 % nominal; the true geometry gives 18.6 % too.
    table = tabulate(parse_spec(MATERIAL).eval, GRID, name="gold").values
    tab_cal, _ = rel_rms(calibrated, table)
    tab_nom, _ = rel_rms(nominal, table)
    tab_ideal, _ = rel_rms(ideal, table)
    assert tab_cal < 0.22 and tab_nom > 0.3 and abs(tab_cal - tab_ideal) < 0.01, (tab_cal, tab_nom)
    assert n_cal > 1000 and n_nom > 1000
    assert digest(measured.folder) == before  # the original is only read


def test_rebin_writes_a_standalone_session_and_leaves_the_original(scanned):
    root, measured, true_cal, _ = scanned
    before = digest(measured.folder)
    seen = []
    new = rebin(measured, true_cal, out=root / "again", progress=lambda d, t: seen.append((d, t)))
    assert seen == [(i, 5) for i in range(1, 6)]
    assert digest(measured.folder) == before
    assert new.state == "finished" and new.angles_deg == measured.angles_deg
    assert new.rig_calibration.to_dict() == true_cal.to_dict()
    assert new.info["rebinned_from"]["session"] == str(measured.folder)
    assert new.info["bench"] == measured.info["bench"]  # the nominal bench, kept
    # Its own files: EXRs hard-linked (same filesystem), samples and bins new and different.
    for entry in new.journal():
        exr = new.folder / entry["hdr"]
        src = measured.folder / entry["hdr"]
        assert exr.stat().st_ino == src.stat().st_ino and exr.read_bytes() == src.read_bytes()
        assert (new.folder / entry["samples"]).is_file() and entry["raw"] == []
    a, b = digest(new.folder), digest(measured.folder)
    assert a["bins.npz"] != b["bins.npz"]
    assert not list((root).glob(".again.rebin-*"))  # no staging folder left
    # Reopened from disk it is a session like any other.
    again = Session.open(root / "again")
    assert np.isfinite(measured_table(again).values).sum() > 1000


def test_rebin_refusals(scanned, tmp_path):
    _, measured, true_cal, _ = scanned
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(BrdflabError, match="not an empty folder"):
        rebin(measured, true_cal, out=tmp_path / "full")
    with pytest.raises(BrdflabError, match="inside the source"):
        rebin(measured, true_cal, out=measured.folder / "sub")
    other = dataclasses.replace(true_cal, rig="lab-2")
    with pytest.raises(ConfigError, match="rig 'lab-2', not 'sim-small'"):
        rebin(measured, other, out=tmp_path / "new")
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full"]  # no staging left


def test_a_crash_mid_rebin_leaves_no_target(scanned, tmp_path):
    _, measured, true_cal, _ = scanned

    def boom(done, total):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        rebin(measured, true_cal, out=tmp_path / "new", progress=boom)
    assert list(tmp_path.iterdir()) == []
