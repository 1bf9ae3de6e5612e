"""HDR: raw decoding, the inverse-variance merge, 2×2 binning, EXR files, exposure choice."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from core.acquisition.bench import PinholeCamera
from core.acquisition.hdr import (
    NoiseModel,
    bin_rgb,
    binned_camera,
    choose_exposures,
    hdr_from_raws,
    ladder,
    merge_binned,
    merge_bracket,
    meter,
    read_exr,
    read_raw,
    write_exr,
)
from core.errors import ConfigError, FormatError
from devices.cameras.dng import write_dng
from devices.cameras.sensor import SensorModel, cfa_colours

SENSOR = SensorModel()
NOISE = NoiseModel(SENSOR.gain_e_per_dn, SENSOR.read_noise_e, SENSOR.range_dn)
EXPOSURES = (0.001, 0.004, 0.016, 0.064, 0.25)


def bracket(tmp_path, radiance, exposures=EXPOSURES, *, cfa="RGGB", seed=0):
    """Real DNGs of a mosaic radiance (signal per second) through the sensor model."""
    rng = np.random.default_rng(seed)
    paths = []
    for i, t in enumerate(exposures):
        raw = SENSOR.expose(radiance * t, rng)
        paths.append(
            write_dng(
                tmp_path / f"f_{i}.dng",
                raw,
                exposure_s=t,
                black_level=SENSOR.black_level,
                white_level=SENSOR.white_level,
                cfa=cfa,
            )
        )
    return paths


def test_read_raw_gives_linear_signal_and_colours(tmp_path):
    x = np.full((24, 32), 20.0)
    (path,) = bracket(tmp_path, x, (0.01,))
    img = read_raw(path)
    assert img.signal.shape == (24, 32) and img.signal.dtype == np.float32
    assert img.exposure_s == pytest.approx(0.01)
    np.testing.assert_array_equal(img.colours, cfa_colours("RGGB", 24, 32))
    assert abs(float(img.signal.mean()) - 0.2) < 0.002


def test_merge_recovers_known_radiance_within_noise(tmp_path):
    # A ramp from dark to far beyond what the longest frames can hold.
    x = np.geomspace(0.5, 900.0, 24 * 64).reshape(24, 64)
    frames = [read_raw(p) for p in bracket(tmp_path, x)]
    merged = merge_bracket(frames, noise=NOISE)
    assert merged.dtype == np.float32 and np.all(np.isfinite(merged))
    rel = merged / x - 1
    # Expected noise of the inverse-variance estimate: 1/sqrt(Σ 1/var_i) over usable frames.
    g, r2 = NOISE.shot, NOISE.read_var
    t = np.array(EXPOSURES)[:, None, None]
    ok = x * t < 0.95
    inv_var = np.where(ok, t * t / (g * x * t + r2), 0.0).sum(axis=0)
    sigma = 1 / np.sqrt(inv_var) / x
    z = rel / sigma
    assert abs(float(np.mean(z))) < 0.15  # unbiased
    assert 0.7 < float(np.std(z)) < 1.3  # and as noisy as the bracket allows, no more
    # The brightest pixels are saturated in all but the shortest frame(s), yet accurate.
    assert np.all(np.abs(rel[x > 300]) < 0.03)


def test_saturated_frames_are_ignored_and_fully_saturated_is_nan(tmp_path):
    x = np.full((24, 24), 100.0)  # saturates at t >= 0.0095
    x[:4] = 1e6  # saturated even in the shortest frame
    frames = [read_raw(p) for p in bracket(tmp_path, x)]
    merged = merge_bracket(frames, noise=NOISE)
    assert np.all(np.isnan(merged[:4]))
    good = merged[4:]
    assert abs(float(np.mean(good)) / 100 - 1) < 0.003
    # Including the clipped frames would pull the estimate far down.
    only_short = merge_bracket(frames[:2], noise=NOISE)[4:]
    assert abs(float(np.mean(only_short)) / 100 - 1) < 0.005


@pytest.mark.parametrize("cfa", ["RGGB", "GBRG", "BGGR"])
def test_the_compiled_merge_equals_merge_then_bin_bit_for_bit(tmp_path, cfa):
    pytest.importorskip("numba")
    rng = np.random.default_rng(3)
    x = rng.lognormal(3.0, 2.0, (31, 41))  # odd sizes: the last row and column are dropped
    x[:3, :5] = 1e6  # saturated in every frame: NaN
    x[5, 5] = 0.0
    frames = [read_raw(p) for p in bracket(tmp_path, x, cfa=cfa)]
    for subset in (frames, frames[2:], frames[:1]):
        for iterations in (2, 0):
            want = bin_rgb(
                merge_bracket(subset, noise=NOISE, iterations=iterations), subset[0].colours
            )
            got = merge_binned(subset, noise=NOISE, iterations=iterations)
            assert got.dtype == np.float32 and got.shape == (15, 20, 3)
            np.testing.assert_array_equal(got, want)
    assert np.isnan(merge_binned(frames, noise=NOISE)[0, 0]).all()


def test_merge_binned_without_numba_is_merge_then_bin(tmp_path, monkeypatch):
    monkeypatch.setenv("BRDFLAB_NUMBA", "0")
    frames = [read_raw(p) for p in bracket(tmp_path, np.full((24, 24), 50.0))]
    want = bin_rgb(merge_bracket(frames, noise=NOISE), frames[0].colours)
    np.testing.assert_array_equal(merge_binned(frames, noise=NOISE), want)
    with pytest.raises(ConfigError, match="at least one frame"):
        merge_binned([], noise=NOISE)


def test_dark_pixels_stay_unbiased(tmp_path):
    x = np.zeros((48, 48))
    frames = [read_raw(p) for p in bracket(tmp_path, x, (0.01, 0.04))]
    assert np.any(frames[0].signal < 0)  # negative samples are kept, not dropped
    merged = merge_bracket(frames, noise=NOISE)
    sigma = np.sqrt(NOISE.read_var) / 0.04
    assert abs(float(merged.mean())) < 4 * sigma / np.sqrt(merged.size)


@pytest.mark.parametrize("cfa", ["RGGB", "BGGR", "GRBG"])
def test_bin_rgb_averages_greens_and_keeps_red_and_blue(cfa):
    colours = cfa_colours(cfa, 4, 6)
    mosaic = np.choose(colours, [np.full((4, 6), 1.0), np.full((4, 6), 2.0), np.full((4, 6), 3.0)])
    mosaic[colours == 1] += np.where(np.arange(12) % 2, 0.5, -0.5)
    rgb = bin_rgb(mosaic, colours)
    assert rgb.shape == (2, 3, 3)
    np.testing.assert_allclose(rgb[..., 0], 1.0)
    np.testing.assert_allclose(rgb[..., 1], 2.0)
    np.testing.assert_allclose(rgb[..., 2], 3.0)


def test_hdr_from_raws_bins_to_half_resolution(tmp_path):
    x = np.full((24, 32), 50.0)
    hdr = hdr_from_raws(bracket(tmp_path, x), noise=NOISE)
    assert hdr.radiance.shape == (12, 16, 3) and hdr.radiance.dtype == np.float32
    assert abs(float(hdr.radiance.mean()) / 50 - 1) < 0.005
    assert hdr.meta["raw"] == [f"f_{i}.dng" for i in range(5)]


def test_binned_camera_maps_raw_coordinates_to_binned_ones():
    cam = PinholeCamera(800.0, 810.0, 159.5, 119.5, 320, 240)
    half = binned_camera(cam)
    assert (half.width, half.height) == (160, 120)
    point = np.array([[1.3, -2.1, 1000.0]])
    u_raw = cam.project(point)[0]
    u_half = half.project(point)[0]
    np.testing.assert_allclose(u_half, (u_raw - 0.5) / 2)


def test_missing_and_corrupt_raws_are_one_line_format_errors(tmp_path):
    with pytest.raises(FormatError, match="missing"):
        read_raw(tmp_path / "none.dng")
    bad = tmp_path / "bad.dng"
    bad.write_bytes(b"II*\x00 this is not a raw file" * 10)
    with pytest.raises(FormatError, match=r"bad\.dng"):
        read_raw(bad)
    (good,) = bracket(tmp_path, np.ones((24, 24)), (0.01,))
    cut = tmp_path / "cut.dng"
    cut.write_bytes(good.read_bytes()[:200])
    with pytest.raises(FormatError, match=r"cut\.dng"):
        hdr_from_raws([good, cut])


def test_exr_round_trip_keeps_float32_and_metadata(tmp_path):
    rng = np.random.default_rng(1)
    img = (rng.random((7, 9, 3)) * 1e6).astype(np.float32)  # beyond float16's range
    img[0, 0, 1] = np.nan
    meta = {"angle_deg": 12.5, "raw": ["a_0.dng"], "units": "signal/s"}
    path = write_exr(tmp_path / "x.exr", img, meta=meta)
    back, meta_back = read_exr(path)
    np.testing.assert_array_equal(back, img)
    assert meta_back == meta
    assert [p.name for p in tmp_path.iterdir()] == ["x.exr"]  # no temporary left behind


def test_truncated_exr_is_a_format_error_naming_the_file(tmp_path):
    path = write_exr(tmp_path / "x.exr", np.ones((64, 64, 3), np.float32))
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(FormatError, match=r"x\.exr"):
        read_exr(path)
    with pytest.raises(FormatError, match="missing"):
        read_exr(tmp_path / "gone.exr")


def test_ladder_is_geometric_and_reaches_the_longest():
    assert ladder(0.001, 0.25, ratio=4.0) == pytest.approx((0.001, 0.004, 0.016, 0.064, 0.256))
    assert ladder(0.01, 0.01) == (0.01,)


def test_choose_exposures_from_metering():
    x = np.array([2000.0, 50.0, 1.0, 0.5, 0.0, np.nan])
    times = choose_exposures(x, noise=NOISE, ratio=4.0)
    assert times[0] == pytest.approx(0.8 / 2000.0)  # brightest at 80 % of the range
    # The dark end (5th percentile of lit values) reaches SNR 10 in the longest frame.
    dark = float(np.percentile(x[np.isfinite(x) & (x > 0)], 5))
    s = dark * times[-1]
    assert s / np.sqrt(NOISE.shot * s + NOISE.read_var) >= 10
    assert all(b / a == pytest.approx(4.0) for a, b in itertools.pairwise(times))


def test_meter_shortens_until_nothing_is_clipped():
    truth = np.array([100.0, 5.0])
    shots = []

    def capture(t):
        shots.append(t)
        return np.minimum(truth * t, 1.0)

    est = meter(capture, start_s=0.1)
    assert shots[0] == 0.1 and shots[-1] < 0.0095
    np.testing.assert_allclose(est, truth)
