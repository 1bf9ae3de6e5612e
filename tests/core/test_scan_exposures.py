"""Auto-bracketing in the scan, and resume equal to an uninterrupted scan.

Both on the simulated rig (Modbus turntable on a fake clock, sim camera writing DNGs) over a
coarse 8×8×16 grid, a few arm angles each.
"""

from __future__ import annotations

import numpy as np
import pytest

from core import plans
from core.acquisition.bench import sphere_pixels
from core.acquisition.binning import SphereGeometry, map_pixels, trimmed_mean
from core.acquisition.calibration.procedure import white_reference
from core.acquisition.hdr import SATURATION, NoiseModel, bin_rgb, read_exr, read_raw
from core.acquisition.photo import AUTO
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.scan import Binned, scan
from core.acquisition.session import Session
from core.errors import ConfigError
from core.grid import Grid

from .scan_rig import EXPOSURES, binned, sim_bench, sim_devices

GRID = Grid(8, 8, 16)
ANGLES = (30.0, 75.0, 140.0)
SHINY = "ggx(roughness=0.05,fresnel=gold)"


def new_session(folder, *, angles=ANGLES):
    return Session.create(
        folder,
        bench=sim_bench(),
        plan=plans.dense(GRID),
        angles_deg=angles,
        exposures_s=EXPOSURES,
        calibration=RadiometricScale(np.ones(3)),
    )


def run(devices, session, *, exposures, stop_after_binned=None):
    gen = scan(
        devices,
        session.bench,
        session.plan,
        session,
        calibration=session.calibration,
        exposures=exposures,
    )
    n = 0
    for ev in gen:
        if isinstance(ev, Binned):
            n += 1
            if stop_after_binned is not None and n >= stop_after_binned:
                gen.close()  # a pause (Ctrl-C or close) right after this angle
                break
    return Session.open(session.folder)


def binned_signal(path):
    raw = read_raw(path)
    return bin_rgb(raw.signal, raw.colours)


def test_auto_bracket_clips_no_sphere_pixel_and_lifts_the_dark_ones(tmp_path):
    with sim_devices(material=SHINY, quiet=False) as dev:
        s = run(dev, new_session(tmp_path / "s"), exposures=AUTO)
        noise = NoiseModel.from_metadata(dev.camera.metadata())
    assert s.state == "finished" and s.info["exposure_mode"] == AUTO
    bench = binned(s.bench)
    cam = bench.camera
    hits = sphere_pixels(cam, bench.sphere)
    on_sphere = np.zeros((cam.height, cam.width), bool)
    on_sphere[hits.pixels[:, 1], hits.pixels[:, 0]] = True
    geo = SphereGeometry(bench)
    used = []
    for entry in s.journal():
        t = entry["exposures_s"]
        assert entry["exposure_mode"] == AUTO and t == sorted(t) and len(t) >= 2
        assert entry["metering"]["raw"] and all(
            (s.folder / p).is_file() for p in entry["metering"]["raw"]
        )
        used += t
        shortest = binned_signal(s.folder / entry["raw"][0])
        # Nothing on the sphere saturated, and the highlight not wastefully dim (target 0.8).
        assert 0.5 < shortest[on_sphere].max() < SATURATION
        longest = binned_signal(s.folder / entry["raw"][-1])
        light = s.bench.arm.light_position(entry["actual_deg"])
        flat = geo.flat[map_pixels(geo, light, GRID).pixel]
        # The dark end (5th percentile over the binned pixels' values, as AutoExposure
        # defines it) clears the noise floor: SNR near the target 10 (metering is noisy).
        dark = np.percentile(longest.reshape(-1, 3)[flat], 5.0)
        floor = np.sqrt(noise.shot * dark + noise.read_var)
        assert dark > 5 * floor, (entry["actual_deg"], dark / floor)
        radiance, _ = read_exr(s.folder / entry["hdr"])
        assert np.isfinite(radiance[on_sphere]).all()
    assert s.info["exposure_bounds_s"] == [min(used), max(used)]


def hdr_variance(radiance, exposures, noise):
    """Predicted variance of merged, 2×2-binned radiance (inverse-variance merge)."""
    x = np.maximum(np.nan_to_num(radiance), 0.0).astype(np.float64)
    info = np.zeros_like(x)
    for t in exposures:
        unsaturated = x * t < SATURATION
        info += np.where(unsaturated, t * t / (noise.shot * x * t + noise.read_var), 0.0)
    var = 1.0 / np.maximum(info, 1e-30)
    var[..., 1] /= 2  # green: the mean of two photosites
    return var


def test_auto_scan_agrees_with_the_fixed_ladder_within_noise(tmp_path):
    results = {}
    for name, exposures in (("fixed", EXPOSURES), ("auto", AUTO)):
        with sim_devices(quiet=False, seed=1 if name == "auto" else 0) as dev:
            results[name] = run(dev, new_session(tmp_path / name), exposures=exposures)
            noise = NoiseModel.from_metadata(dev.camera.metadata())
    fixed, auto = results["fixed"], results["auto"]
    bench = binned(fixed.bench)
    geo = SphereGeometry(bench)
    for a, b in zip(fixed.journal(), auto.journal(), strict=True):
        assert b["exposures_s"] != a["exposures_s"]
        ra, _ = read_exr(fixed.folder / a["hdr"])
        rb, _ = read_exr(auto.folder / b["hdr"])
        light = fixed.bench.arm.light_position(a["actual_deg"])
        flat = geo.flat[map_pixels(geo, light, GRID).pixel]  # the pixels the binning uses
        xa, xb = ra.reshape(-1, 3)[flat], rb.reshape(-1, 3)[flat]
        va = hdr_variance(ra, a["exposures_s"], noise).reshape(-1, 3)[flat]
        vb = hdr_variance(rb, b["exposures_s"], noise).reshape(-1, 3)[flat]
        z = np.abs(xb - xa) / np.sqrt(va + vb)
        # Independent noise, same scene: |z| is half-normal (median 0.67, 99.9 % below 3.3).
        assert np.median(z) < 0.8 and np.percentile(z, 99.9) < 4.5, (
            a["actual_deg"],
            np.median(z),
            np.percentile(z, 99.9),
        )


def test_auto_white_reference_gives_the_true_scale(tmp_path):
    s = new_session(tmp_path / "s")
    with sim_devices(quiet=False) as dev:
        dev.camera.link(view=lambda: "reference")
        ref = white_reference(
            dev, s.bench, directory=s.folder, albedo=0.99, angle_deg=20.0, exposures=AUTO
        )
    cal = ref.scale
    np.testing.assert_allclose(cal.scale, dev.camera.responsivity, rtol=0.01)
    assert sorted(p.name for p in (s.folder / "raw").glob("reference_m*.dng"))


def test_bad_exposures_are_config_errors(tmp_path):
    s = new_session(tmp_path / "s")
    with sim_devices() as dev:
        for bad in ("fast", [], [0.01, -1.0]):
            with pytest.raises(ConfigError, match=r"exposure|bracket"):
                run(dev, s, exposures=bad)


def test_resume_seeded_per_file_gives_bit_identical_bins(tmp_path):
    """With noise seeded from each frame's file name, resume equals an uninterrupted scan."""
    with sim_devices(quiet=False) as dev:
        dev.camera.noise_per_file = True
        whole = run(dev, new_session(tmp_path / "whole"), exposures=EXPOSURES)
    with sim_devices(quiet=False) as dev:
        dev.camera.noise_per_file = True
        paused = run(dev, new_session(tmp_path / "parts"), exposures=EXPOSURES, stop_after_binned=1)
    assert paused.state == "paused" and len(paused.journal()) == 1
    with sim_devices(quiet=False) as dev:  # fresh devices, as a new process would have
        dev.camera.noise_per_file = True
        resumed = run(dev, paused, exposures=EXPOSURES)
    assert resumed.state == "finished"
    with np.load(whole.folder / "bins.npz") as a, np.load(resumed.folder / "bins.npz") as b:
        for key in ("bins", "mean", "count"):
            np.testing.assert_array_equal(a[key], b[key])


def test_resume_reseeded_per_frame_agrees_within_noise(tmp_path):
    """The default camera draws new noise after a restart: bins agree to k·σ/√n."""
    with sim_devices(quiet=False) as dev:
        whole = run(dev, new_session(tmp_path / "whole"), exposures=EXPOSURES)
    with sim_devices(quiet=False) as dev:
        run(dev, new_session(tmp_path / "parts"), exposures=EXPOSURES, stop_after_binned=1)
    with sim_devices(quiet=False) as dev:
        resumed = run(dev, Session.open(tmp_path / "parts"), exposures=EXPOSURES)
    sa, sb = whole.all_samples(), resumed.all_samples()
    np.testing.assert_array_equal(np.sort(sa.bins), np.sort(sb.bins))
    ma, n = trimmed_mean(sa.bins, sa.values, n_bins=GRID.size)
    mb, _ = trimmed_mean(sb.bins, sb.values, n_bins=GRID.size)
    assert not np.array_equal(ma, mb)  # the noise did change
    # σ of one sample per bin and channel from the accumulators (count, Σx, Σx²).
    total = np.zeros((3, GRID.size))
    total_sq = np.zeros((3, GRID.size))
    for c in range(3):
        np.add.at(total[c], sa.bins, sa.values[:, c])
        np.add.at(total_sq[c], sa.bins, sa.values[:, c].astype(np.float64) ** 2)
    used = n >= 4
    mean = total[used] / n[used]
    sigma = np.sqrt(np.maximum(total_sq[used] / n[used] - mean**2, 0.0))
    # Two independent trimmed means differ by about √2·1.2·σ/√n (1.2: the 25 % trim's
    # efficiency loss); the samples of a bin also spread with the BRDF inside it, so σ is
    # an upper bound on the noise and this is a loose check of "noise only".
    z = np.abs(mb[used] - ma[used]) / (sigma / np.sqrt(n[used]) + 1e-12)
    assert np.percentile(z, 99) < 3.0 and z.max() < 6.0
