"""Cameras: the simulated camera's DNGs are physically right; tethered folder; gphoto2 fake."""

from __future__ import annotations

import os
import sys
import types
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import pytest
import rawpy

from core import merl
from core.acquisition.bench import light_terms, sphere_pixels
from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from devices.cameras.charuco import CharucoSpec, facing_pose
from devices.cameras.dng import write_dng
from devices.cameras.gphoto2_camera import Gphoto2Camera, parse_shutter
from devices.cameras.raw_metadata import read_raw_metadata
from devices.cameras.sim_camera import SimCamera, stage_view
from devices.cameras.tethered import REQUEST_NAME, TetheredCamera
from devices.clock import FakeClock
from devices.config import load_rig, parse_rig
from devices.errors import DeviceConnectionError, DeviceError, DeviceTimeoutError
from devices.protocols import Camera, RawFrame

from .test_config import sim_data

BLACK, WHITE = 512, 16383


def decode(frame: RawFrame) -> np.ndarray:
    with rawpy.imread(str(frame.path)) as raw:
        return raw.raw_image_visible.astype(np.float64)


def linear(frame: RawFrame) -> np.ndarray:
    """(raw − black)/(white − black), as the HDR merge reads it."""
    return (decode(frame) - BLACK) / (WHITE - BLACK)


@pytest.fixture(scope="module")
def rig():
    return load_rig("sim-small")


@pytest.fixture
def camera(rig) -> SimCamera:
    cam = rig.build("camera")
    cam.link(arm_angle=lambda: 30.0)
    cam.connect()
    return cam


def disk_mask(cam: SimCamera) -> np.ndarray:
    c = cam.bench.camera
    mask = np.zeros((c.height, c.width), dtype=bool)
    px = sphere_pixels(c, cam.bench.sphere).pixels
    mask[px[:, 1], px[:, 0]] = True
    return mask


# -- simulated camera ---------------------------------------------------------------------------


def test_sim_camera_satisfies_the_protocol_and_reports_metadata(camera):
    assert isinstance(camera, Camera)
    meta = camera.metadata()
    assert (meta["width"], meta["height"], meta["cfa"]) == (320, 240, "RGGB")
    assert (meta["black_level"], meta["white_level"]) == (BLACK, WHITE)
    assert "GGX" in str(meta["material"])


def test_dng_decodes_with_rawpy(camera, tmp_path):
    frames = camera.capture_bracket([0.004, 0.016], tmp_path, "f")
    assert [f.path.name for f in frames] == ["f_0.dng", "f_1.dng"]
    for frame, t in zip(frames, (0.004, 0.016), strict=True):
        assert frame.exposure_s == t
        with rawpy.imread(str(frame.path)) as raw:
            assert raw.raw_image_visible.shape == (240, 320)
            assert list(raw.black_level_per_channel) == [BLACK] * 4
            assert raw.white_level == WHITE
            pattern = "".join(chr(raw.color_desc[i]) for i in raw.raw_pattern.ravel())
            assert pattern == "RGGB"
            assert raw.other.shutter_speed == pytest.approx(t, rel=1e-6)
        info = read_raw_metadata(frame.path)
        assert info["cfa"] == "RGGB" and info["exposure_s"] == pytest.approx(t, rel=1e-6)
        assert frame.metadata["sim_arm_angle_deg"] == 30.0


def test_signal_over_exposure_is_proportional_within_the_noise(camera, tmp_path):
    exposures = (0.064, 0.25)
    short, long_ = camera.capture_bracket(exposures, tmp_path, "lin")
    rate = camera.radiance_mosaic(30.0) * camera.responsivity  # noise-free signal per second
    # Chosen on the noise-free signal, so that noise does not bias the selection.
    ok = (rate * exposures[1] < 0.8) & (rate * exposures[0] > 0.005)
    assert ok.sum() > 5000
    ratio = (linear(short) / exposures[0])[ok].sum() / (linear(long_) / exposures[1])[ok].sum()
    assert ratio == pytest.approx(1.0, abs=0.005)
    # And each frame scatters about the noise-free signal as the noise model says.
    sensor = camera.sensor
    for frame, t in zip((short, long_), exposures, strict=True):
        expected = rate * t * sensor.range_dn
        sigma = np.sqrt(
            expected / sensor.gain_e_per_dn + (sensor.read_noise_e / sensor.gain_e_per_dn) ** 2
        )
        z = ((decode(frame) - BLACK - expected) / sigma)[ok]
        assert abs(z.mean()) < 0.05 and z.std() == pytest.approx(1.0, abs=0.05)


def test_long_exposures_clip_at_the_white_level(camera, tmp_path):
    (frame,) = camera.capture_bracket([2.0], tmp_path, "sat")
    raw = decode(frame)
    assert raw.max() == WHITE
    assert np.count_nonzero(raw == WHITE) > 1000


def test_sphere_disk_is_where_the_geometry_says_and_the_rest_is_black(camera, tmp_path):
    camera.link(arm_angle=lambda: 0.0)  # light towards the camera: nearly all the disk is lit
    (frame,) = camera.capture_bracket([0.064], tmp_path, "disk")
    dn = decode(frame) - BLACK
    mask = disk_mask(camera)
    assert mask.sum() == pytest.approx(np.pi * 101.6**2, rel=0.03)
    off = dn[~mask]
    read_dn = camera.sensor.read_noise_e / camera.sensor.gain_e_per_dn
    assert abs(off.mean()) < 0.05 and off.std() == pytest.approx(read_dn, rel=0.1)
    assert np.median(dn[mask]) > 50 * read_dn
    # The disk's centroid is the projected sphere centre.
    rows, cols = np.nonzero(dn > 20 * read_dn)
    centre = camera.bench.camera.project(camera.bench.sphere.centre[None])[0]
    assert np.hypot(cols.mean() - centre[0], rows.mean() - centre[1]) < 2.0


def highlight(cam: SimCamera, frame: RawFrame) -> np.ndarray:
    """Centroid (col, row) of the brightest 0.2 % of the pixels."""
    dn = decode(frame)
    rows, cols = np.nonzero(dn >= np.quantile(dn, 0.998))
    return np.array([cols.mean(), rows.mean()])


def expected_highlight(cam: SimCamera, angle: float) -> np.ndarray:
    """Where the mirror direction meets the camera: the normal halfway to light and camera."""
    bench = cam.bench
    c = bench.sphere.centre
    to_light = bench.arm.light_position(angle) - c
    to_cam = bench.camera.centre - c
    h = to_light / np.linalg.norm(to_light) + to_cam / np.linalg.norm(to_cam)
    h /= np.linalg.norm(h)
    return bench.camera.project((c + bench.sphere.radius * h)[None])[0]


def test_light_follows_the_turntables_actual_angle(camera, tmp_path):
    angle = {"now": 30.0}
    camera.link(arm_angle=lambda: angle["now"])
    (at30,) = camera.capture_bracket([0.002], tmp_path, "a30")
    angle["now"] = 60.0  # the arm moved: the same camera, no other change
    (at60,) = camera.capture_bracket([0.002], tmp_path, "a60")
    h30, h60 = highlight(camera, at30), highlight(camera, at60)
    assert np.linalg.norm(h30 - expected_highlight(camera, 30.0)) < 3.0
    assert np.linalg.norm(h60 - expected_highlight(camera, 60.0)) < 3.0
    assert np.linalg.norm(h60 - h30) > 15.0
    assert at60.metadata["sim_arm_angle_deg"] == 60.0


def test_white_reference_gives_rho_over_pi_times_irradiance(camera, tmp_path, rig):
    position = {"mm": rig.geometry.stage_reference_mm}
    view = stage_view(
        lambda: position["mm"],
        sample_mm=rig.geometry.stage_sample_mm,
        reference_mm=rig.geometry.stage_reference_mm,
    )
    camera.link(view=view, arm_angle=lambda: 40.0)
    t = 0.064
    (frame,) = camera.capture_bracket([t], tmp_path, "white")
    assert frame.metadata["sim_view"] == "reference"
    bench = camera.bench
    hits = sphere_pixels(bench.camera, bench.sphere)
    terms = light_terms(
        hits.points, hits.normals, bench.arm.light_position(40.0), intensity=camera.intensity
    )
    predicted = 0.99 / np.pi * terms.irradiance * camera.responsivity * t
    region = predicted > 0.1  # well lit, unsaturated: the formula, not the clipping, is tested
    assert region.sum() > 3000 and predicted.max() < 0.9
    measured = linear(frame)[hits.pixels[region, 1], hits.pixels[region, 0]]
    assert measured.mean() == pytest.approx(predicted[region].mean(), rel=0.005)
    # All three colour channels see the same white.
    colours = camera._colours[hits.pixels[region, 1], hits.pixels[region, 0]]
    ratios = [
        measured[colours == k].mean() / predicted[region][colours == k].mean() for k in range(3)
    ]
    np.testing.assert_allclose(ratios, 1.0, atol=0.01)
    # Half-way between the positions the camera sees neither sphere.
    position["mm"] = 45.0
    (empty,) = camera.capture_bracket([t], tmp_path, "none")
    assert empty.metadata["sim_view"] == "none"
    assert abs((decode(empty) - BLACK).mean()) < 0.05


def test_frames_are_deterministic_for_a_seed(rig, tmp_path):
    def bracket(seed: int, folder: str) -> list[np.ndarray]:
        rc = rig.with_settings("camera", seed=seed)
        cam = rc.build("camera")
        cam.link(arm_angle=lambda: 45.0)
        cam.connect()
        (tmp_path / folder).mkdir()
        return [decode(f) for f in cam.capture_bracket([0.004, 0.016], tmp_path / folder, "s")]

    a, b, c = bracket(7, "a"), bracket(7, "b"), bracket(8, "c")
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[0], a[1])


def test_merl_file_as_the_sample(rig, tmp_path):
    albedo = np.array([0.6, 0.4, 0.2])
    values = np.broadcast_to((albedo / np.pi)[:, None, None, None], (3, 16, 16, 32))
    path = merl.save(TabulatedBrdf(values), tmp_path / "diffuse.binary")
    # Each photosite at its centre (pixel_samples = 1): exactly the table times E there; over
    # its area near the peak (the default), the same to the irradiance's change over a pixel.
    for samples, rtol in ((1, 1e-9), (None, 1e-4)):
        settings = {"material": str(path)} | ({"pixel_samples": samples} if samples else {})
        cam = rig.with_settings("camera", **settings).build("camera")
        cam.link(arm_angle=lambda: 20.0)
        cam.connect()
        assert cam.metadata()["material"] == "diffuse.binary"
        bench = cam.bench
        hits = sphere_pixels(bench.camera, bench.sphere)
        terms = light_terms(hits.points, hits.normals, bench.arm.light_position(20.0))
        got = cam.radiance_mosaic(20.0)[hits.pixels[:, 1], hits.pixels[:, 0]]
        colour = cam._colours[hits.pixels[:, 1], hits.pixels[:, 0]]
        want = (albedo / np.pi)[colour] * terms.irradiance
        np.testing.assert_allclose(got, want, rtol=rtol)
        if samples is None:
            assert np.count_nonzero(got != want) > 0  # the photosites near the peak integrated


def test_sim_camera_errors_are_clear(rig, tmp_path):
    cam = rig.build("camera")
    with pytest.raises(DeviceError, match="not connected"):
        cam.capture_bracket([0.01], tmp_path, "x")
    cam.connect()
    with pytest.raises(DeviceError, match="not linked to the light arm"):
        cam.capture_bracket([0.01], tmp_path, "x")
    cam.link(arm_angle=lambda: 0.0)
    with pytest.raises(DeviceError, match="does not exist"):
        cam.capture_bracket([0.01], tmp_path / "missing", "x")
    with pytest.raises(DeviceError, match="positive"):
        cam.set_exposure(0.0)
    assert cam.set_exposure(1e-9) == 1e-5 and cam.set_exposure(100.0) == 30.0
    missing = rig.with_settings("camera", material=str(tmp_path / "nope.binary")).build("camera")
    with pytest.raises(DeviceError, match="cannot load material"):
        missing.connect()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"material": "ggx(roughnes=0.1)"}, r"camera.material: .*unknown parameter 'roughnes'"),
        ({"bayer": "RGBW"}, r"camera.bayer: expected one of"),
        ({"white_level": 100}, r"camera.white_level: expected more than black_level"),
        ({"gain": 1}, r"unknown key camera.gain"),
    ],
)
def test_sim_camera_settings_are_validated(change, message):
    data = sim_data()
    data["camera"].update(change)
    with pytest.raises(ConfigError, match=message):
        parse_rig(data, file="sim.toml")


def test_geometry_keys_for_the_bench():
    data = sim_data()
    data["geometry"]["light_arm_zero"] = [0.0, 1.0, 0.0]
    with pytest.raises(ConfigError, match=r"light_arm_zero: expected a direction perpendicular"):
        parse_rig(data, file="sim.toml")
    data = sim_data()
    data["geometry"]["stage_reference_mm"] = 120.0
    with pytest.raises(ConfigError, match=r"stage_reference_mm: 120 mm is outside"):
        parse_rig(data, file="sim.toml")
    data = sim_data()
    data["geometry"]["camera_distance_mm"] = 5.0
    with pytest.raises(ConfigError, match=r"camera_distance_mm: expected more than"):
        parse_rig(data, file="sim.toml")


# -- tethered folder ----------------------------------------------------------------------------


def make_raw(path: Path, exposure_s: float) -> Path:
    mosaic = np.full((24, 32), 600, dtype=np.uint16)
    return write_dng(path, mosaic, exposure_s=exposure_s, black_level=BLACK, white_level=WHITE)


class DroppingClock(FakeClock):
    """A fake clock that runs ``actions[k]`` at its k-th sleep: the camera software saving."""

    def __init__(self, actions: dict[int, object]) -> None:
        super().__init__()
        self.actions = actions
        self.sleeps = 0

    def sleep(self, seconds: float) -> None:
        self.sleeps += 1
        action = self.actions.get(self.sleeps)
        if action is not None:
            action()
        super().sleep(seconds)


def drop(folder: Path, name: str, exposure_s: float, mtime: float) -> None:
    """Write a raw the way tethering software does, then give it a known mtime."""
    path = make_raw(folder / name, exposure_s)
    os.utime(path, (mtime, mtime))


def test_tethered_camera_collects_new_raws_in_order(tmp_path):
    watch, out = tmp_path / "watch", tmp_path / "session"
    watch.mkdir()
    out.mkdir()
    drop(watch, "OLD_0001.dng", 1.0, 1_000.0)  # already there: not part of the bracket
    (watch / "IMG_0002.jpg").write_bytes(b"jpeg")  # not a raw
    clock = DroppingClock(
        {
            2: lambda: drop(watch, "IMG_0003.dng", 1 / 500, 2_000.0),
            3: lambda: (
                drop(watch, "IMG_0005.dng", 1 / 30, 2_002.0),
                drop(watch, "IMG_0004.dng", 1 / 125, 2_001.0),
            ),
        }
    )
    cam = TetheredCamera(watch, clock=clock, poll_s=0.5, timeout_s=10.0)
    cam.connect()
    assert isinstance(cam, Camera)
    frames = cam.capture_bracket([0.002, 0.008, 0.033], out, "angle_010")
    assert [f.path.name for f in frames] == [f"angle_010_{i}.dng" for i in range(3)]
    assert [Path(str(f.metadata["source"])).name for f in frames] == [
        "IMG_0003.dng",
        "IMG_0004.dng",
        "IMG_0005.dng",
    ]
    # The exposure comes from the raw, not from the request.
    assert [f.exposure_s for f in frames] == pytest.approx([1 / 500, 1 / 125, 1 / 30], rel=1e-6)
    assert frames[2].metadata["requested_exposure_s"] == 0.033
    assert all(f.metadata["exposure_source"] == "raw" for f in frames)
    assert (watch / "IMG_0003.dng").exists()  # copied, originals kept
    request = (watch / REQUEST_NAME).read_text()
    assert '"exposures_s": [0.002, 0.008, 0.033]' in request and "angle_010" in request
    assert clock.monotonic() < 10.0


def test_tethered_camera_moves_and_falls_back_to_the_requested_exposure(tmp_path):
    watch = tmp_path / "watch"
    watch.mkdir()
    # A vendor raw LibRaw cannot parse (here: not a raw at all) keeps the requested time.
    clock = DroppingClock({1: lambda: (watch / "DSC_0001.NEF").write_bytes(b"not a raw")})
    cam = TetheredCamera(watch, clock=clock, keep_originals=False, request_file=False)
    cam.connect()
    (frame,) = cam.capture_bracket([0.25], tmp_path, "x")
    assert frame.path == tmp_path / "x_0.nef" and frame.exposure_s == 0.25
    assert frame.metadata["exposure_source"] == "requested"
    assert not (watch / "DSC_0001.NEF").exists() and not (watch / REQUEST_NAME).exists()


def test_tethered_camera_times_out_cleanly(tmp_path):
    watch = tmp_path / "watch"
    watch.mkdir()
    clock = DroppingClock({3: lambda: drop(watch, "IMG_1.dng", 0.01, 3_000.0)})
    cam = TetheredCamera(watch, clock=clock, poll_s=0.5, timeout_s=5.0)
    cam.connect()
    with pytest.raises(DeviceTimeoutError, match=r"1 of 2 raw files .* within 5 s"):
        cam.capture_bracket([0.01, 0.1], tmp_path, "t")
    assert 5.0 <= clock.monotonic() <= 5.5
    with pytest.raises(DeviceError, match="does not exist"):
        TetheredCamera(tmp_path / "nowhere").connect()


def test_tethered_driver_from_a_rig(tmp_path):
    data = sim_data()
    data["camera"] = {"driver": "tethered", "watch_dir": str(tmp_path), "timeout_s": 30}
    cam = parse_rig(data, file="lab.toml").build("camera")
    assert isinstance(cam, TetheredCamera) and cam.timeout_s == 30.0
    data["camera"]["extensions"] = "dng"
    with pytest.raises(ConfigError, match=r"camera.extensions: expected a list"):
        parse_rig(data, file="lab.toml")


# -- gphoto2 against a fake of python-gphoto2 ---------------------------------------------------


class FakeGPhoto2Error(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(f"[{code}] gphoto2 error")
        self.code = code


class FakeWidget:
    def __init__(self, choices: list[str], value: str) -> None:
        self.choices, self.value = choices, value

    def count_choices(self) -> int:
        return len(self.choices)

    def get_choice(self, i: int) -> str:
        return self.choices[i]

    def set_value(self, value: str) -> None:
        if value not in self.choices:
            raise FakeGPhoto2Error(-2)
        self.value = value


class FakeFile:
    def __init__(self, exposure_s: float) -> None:
        self.exposure_s = exposure_s

    def save(self, path: str) -> None:
        make_raw(Path(path), self.exposure_s)


class FakeCamera:
    """What brdflab uses of ``gphoto2.Camera``; ``present=False`` is no camera on USB."""

    present = True
    choices: ClassVar[list[str]] = [
        "bulb",
        "30",
        "1",
        "0.5",
        "1/4",
        "1/60",
        "1/250",
        "1/1000",
        "1/4000",
    ]

    def __init__(self) -> None:
        self.shutter = FakeWidget(self.choices, "1/60")
        self.card: dict[str, float] = {}
        self.shots = 0
        self.exited = False

    def init(self) -> None:
        if not self.present:
            raise FakeGPhoto2Error(-105)

    def exit(self) -> None:
        self.exited = True

    def get_single_config(self, name: str) -> FakeWidget:
        if name != "shutterspeed":
            raise FakeGPhoto2Error(-2)
        return FakeWidget(self.shutter.choices, self.shutter.value)  # a copy, like libgphoto2

    def set_single_config(self, name: str, widget: FakeWidget) -> None:
        self.shutter = widget

    def capture(self, kind: int) -> types.SimpleNamespace:
        assert kind == FAKE_GP.GP_CAPTURE_IMAGE
        name = f"IMG_{self.shots:04d}.DNG"
        self.shots += 1
        self.card[name] = parse_shutter(self.shutter.value)
        return types.SimpleNamespace(folder="/store_00010001/DCIM/100EOS", name=name)

    def file_get(self, folder: str, name: str, kind: int) -> FakeFile:
        assert kind == FAKE_GP.GP_FILE_TYPE_NORMAL
        return FakeFile(self.card[name])

    def file_delete(self, folder: str, name: str) -> None:
        del self.card[name]

    def get_abilities(self) -> types.SimpleNamespace:
        return types.SimpleNamespace(model="Fake EOS")


FAKE_GP = types.SimpleNamespace(
    Camera=FakeCamera, GPhoto2Error=FakeGPhoto2Error, GP_CAPTURE_IMAGE=0, GP_FILE_TYPE_NORMAL=1
)


def test_parse_shutter():
    assert parse_shutter("1/250") == 0.004 and parse_shutter("0.3") == 0.3
    assert parse_shutter("30") == 30.0 and parse_shutter("2s") == 2.0 and parse_shutter('1"') == 1
    assert parse_shutter("bulb") is None and parse_shutter("auto") is None


def test_gphoto2_bracket_sets_shutter_fires_and_downloads(tmp_path):
    cam = Gphoto2Camera(gphoto2=FAKE_GP)
    cam.connect()
    assert isinstance(cam, Camera)
    assert cam.metadata()["model"] == "Fake EOS"
    assert cam.set_exposure(0.005) == 0.004  # nearest in stops: 1/250
    frames = cam.capture_bracket([0.001, 0.02, 0.3], tmp_path, "b")
    assert [f.path.name for f in frames] == ["b_0.dng", "b_1.dng", "b_2.dng"]
    assert [f.exposure_s for f in frames] == pytest.approx([0.001, 1 / 60, 0.25], rel=1e-6)
    assert frames[1].metadata["camera_file"] == "/store_00010001/DCIM/100EOS/IMG_0001.DNG"
    assert cam._camera.card == {}  # deleted from the card after download
    camera_obj = cam._camera
    cam.close()
    cam.close()
    assert camera_obj.exited


def test_gphoto2_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(FakeCamera, "present", False)
    with pytest.raises(DeviceConnectionError, match="gphoto2 found no camera"):
        Gphoto2Camera(gphoto2=FAKE_GP).connect()
    monkeypatch.setattr(FakeCamera, "present", True)
    monkeypatch.setattr(FakeCamera, "choices", ["bulb", "auto"])
    with pytest.raises(DeviceError, match="manual"):
        Gphoto2Camera(gphoto2=FAKE_GP).connect()
    with pytest.raises(DeviceError, match="not connected"):
        Gphoto2Camera(gphoto2=FAKE_GP).set_exposure(0.01)
    monkeypatch.setitem(sys.modules, "gphoto2", None)  # as if python-gphoto2 were missing
    data = sim_data()
    data["camera"] = {"driver": "gphoto2"}
    cam = parse_rig(data, file="lab.toml").build("camera")  # building needs no gphoto2
    with pytest.raises(DeviceError, match=r"pip install 'brdflab\[gphoto2\]'"):
        cam.connect()


# -- ChArUco calibration views ------------------------------------------------------------------


def test_charuco_views_detect_where_the_pose_projects(camera, tmp_path):
    spec = CharucoSpec()
    detector = cv2.aruco.CharucoDetector(spec.board())
    cam = camera.bench.camera
    for k, tilt in enumerate([(0, 0), (25, 0), (0, 25), (-20, 15), (15, -25)]):
        rot, origin = facing_pose(cam, spec, distance_mm=1000.0, tilt_deg=tilt)
        frame = camera.capture_charuco(
            tmp_path / f"board_{k}.dng", rotation=rot, translation=origin
        )
        grey = np.clip(linear(frame) / (0.85 * 0.7) * 255, 0, 255).astype(np.uint8)
        corners, ids, _, _ = detector.detectBoard(grey)
        assert ids is not None and len(ids) == len(spec.corners_mm())
        truth = cam.project(spec.corners_mm() @ rot.T + origin)[ids.ravel()]
        assert np.abs(corners.reshape(-1, 2) - truth).max() < 0.5
