"""Rig files: validation errors name the file and the key; drivers come from entry points."""

from __future__ import annotations

import dataclasses
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

from core.acquisition.bench import sphere_outline
from core.errors import ConfigError, FormatError
from devices import registry
from devices.cameras.sim_camera import SimCamera
from devices.config import builtin_rig, is_simulated, load_rig, parse_rig
from devices.modbus_turntable import ModbusTurntable
from devices.protocols import SoftLimits
from devices.zaber_stage import ZaberStage

SIM = builtin_rig("sim-small")


def sim_data() -> dict:
    return tomllib.loads(SIM.read_text())


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path


def test_sim_rig_loads_and_builds_devices():
    rig = load_rig("sim-small")
    assert rig.name == "sim-small" and set(rig.roles) == {"turntable", "stage", "camera"}
    assert rig.roles["turntable"].driver == "modbus-tcp"
    assert rig.geometry.limits["turntable"] == SoftLimits(-170.0, 170.0)
    assert rig.geometry.exposure_ladder_s[0] == 0.001
    assert rig.geometry.light_arm_axis == (0.0, 1.0, 0.0)
    assert isinstance(rig.build("turntable"), ModbusTurntable)
    stage = rig.build("stage")
    assert isinstance(stage, ZaberStage) and stage.url == "socket://127.0.0.1:5021"
    assert isinstance(rig.build("camera"), SimCamera)
    assert rig.snapshot()["geometry"]["limits"]["stage"] == [0.0, 90.0]


def test_the_default_sim_rig_has_a_lab_camera_and_sim_small_the_same_bench():
    """``--rig sim`` is a camera a lab would use: ≥ 5 Mpx, 14 bit, the sphere filling
    ≥ 80 % of the frame height, centred; ``sim-small`` is the same rig with a small one."""
    rig, small = load_rig("sim"), load_rig("sim-small")
    assert rig.name == "sim" and small.name == "sim-small"
    cam = rig.geometry.bench().camera
    assert cam.width * cam.height >= 5_000_000 and (cam.width, cam.height) == (2448, 2048)
    assert rig.roles["camera"].settings["white_level"] == 2**14 - 1
    outline = sphere_outline(cam, rig.geometry.bench().sphere)
    height = outline[:, 1].max() - outline[:, 1].min()
    assert 0.8 * cam.height <= height < cam.height and outline.min() > 0
    assert (cam.cx, cam.cy) == ((cam.width - 1) / 2, (cam.height - 1) / 2)
    assert small.geometry.bench().camera.width * small.geometry.bench().camera.height < 10**5
    same = ("sphere_diameter_mm", "camera_distance_mm", "light_arm_radius_mm", "exposure_ladder_s")
    for key in same:
        assert getattr(rig.geometry, key) == getattr(small.geometry, key), key
    assert {r: c.settings for r, c in rig.roles.items()} == {
        r: c.settings for r, c in small.roles.items()
    }


def test_wrong_type_names_file_and_key(tmp_path):
    text = SIM.read_text().replace("port = 5020", "port = 'abc'")
    with pytest.raises(
        ConfigError, match=r"^rig.toml: turntable.port: expected an integer, got 'abc'$"
    ):
        load_rig(write(tmp_path, text))


def test_unknown_key_is_an_error_naming_it(tmp_path):
    text = SIM.read_text().replace("speed_deg_s = 20.0", "speed_deg_s = 20.0\nsped = 3")
    with pytest.raises(ConfigError, match=r"^rig.toml: unknown key turntable.sped$"):
        load_rig(write(tmp_path, text))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("turntable"), r"sim.toml: turntable: missing \(required\)"),
        (lambda d: d["turntable"].pop("driver"), r"turntable.driver: missing"),
        (
            lambda d: d["turntable"].update(driver="nope"),
            r"turntable.driver: unknown driver 'nope'",
        ),
        (
            lambda d: d["geometry"].update(sphere_diameter_mm=-1),
            r"geometry.sphere_diameter_mm: expected a positive",
        ),
        (
            lambda d: d["geometry"]["limits"].update(stage=[5, 1]),
            r"geometry.limits.stage: expected \[low, high\]",
        ),
        (lambda d: d["geometry"]["limits"].pop("turntable"), r"geometry.limits.turntable: missing"),
        (
            lambda d: d["geometry"].update(exposure_ladder_s=[0.1, 0.01]),
            r"exposure_ladder_s: expected increasing",
        ),
        (
            lambda d: d["geometry"].update(light_arm_axis=[0, 1]),
            r"light_arm_axis: expected 3 numbers",
        ),
        (
            lambda d: d["geometry"]["camera"].update(fx="big"),
            r"geometry.camera.fx: expected a number, got 'big'",
        ),
        (
            lambda d: d["stage"].update(microsteps_per_mm=0),
            r"stage.microsteps_per_mm: expected a positive",
        ),
        (
            lambda d: d["turntable"].update(map={"word_order": "middle"}),
            r"turntable.map.word_order: expected one of big, little",
        ),
        (
            lambda d: d["turntable"].update(map={"status": 4}),
            r"turntable.map.status: register 4 is also speed",
        ),
        (
            lambda d: d["turntable"].update(map={"commands": {"stop": 1}}),
            r"turntable.map.commands: command codes must differ",
        ),
        (
            lambda d: d["turntable"].update(map={"status_bits": {"alarm": 16}}),
            r"turntable.map.status_bits.alarm: expected at most 15",
        ),
        (
            lambda d: d["geometry"].update(light_diameter_mm=-2),
            r"geometry.light_diameter_mm: expected .*0",
        ),
        (
            lambda d: d["geometry"].update(light_diameter_mm=700.0),
            r"geometry.light_diameter_mm: expected less than the light arm's radius",
        ),
        (lambda d: d.update(extra={}), r"sim.toml: unknown key extra"),
        (
            lambda d: d["stage"].update(port=5021),
            r"stage.port: expected a string, got 5021 \(int\)",
        ),
    ],
)
def test_validation_messages(edit, message):
    data = sim_data()
    edit(data)
    with pytest.raises(ConfigError, match=message):
        parse_rig(data, file="sim.toml")


def test_sim_light_is_the_lab_rig_with_a_5_mm_light():
    rig, light = load_rig("sim"), load_rig("sim-light")
    assert light.name == "sim-light" and is_simulated("sim-light")
    assert rig.geometry.light_diameter_mm == 0.0 and light.geometry.light_diameter_mm == 5.0
    assert dataclasses.replace(light.geometry, light_diameter_mm=0.0) == rig.geometry
    assert {r: c.settings for r, c in rig.roles.items()} == {
        r: c.settings for r, c in light.roles.items()
    }


def test_the_lights_size_reaches_the_bench():
    data = sim_data()
    assert parse_rig(data, file="sim.toml").geometry.bench().arm.diameter == 0.0
    data["geometry"]["light_diameter_mm"] = 5
    assert parse_rig(data, file="sim.toml").geometry.bench().arm.diameter == 5.0


def test_optional_stage_and_its_limits(tmp_path):
    data = sim_data()
    data.pop("stage")
    with pytest.raises(ConfigError, match=r"geometry\.limits\.stage: limits for a role"):
        parse_rig(data, file="r.toml")
    data["geometry"]["limits"].pop("stage")
    with pytest.raises(ConfigError, match=r"geometry\.stage_sample_mm: a stage position for a rig"):
        parse_rig(data, file="r.toml")
    del data["geometry"]["stage_sample_mm"], data["geometry"]["stage_reference_mm"]
    assert "stage" not in parse_rig(data, file="r.toml").roles


def test_bad_toml_and_missing_file(tmp_path):
    with pytest.raises(FormatError, match=r"rig\.toml: not valid TOML"):
        load_rig(write(tmp_path, "[turntable\n"))
    with pytest.raises(ConfigError, match="rig file not found"):
        load_rig(tmp_path / "none.toml")
    with pytest.raises(ConfigError, match="no built-in rig named 'moon'"):
        load_rig("moon")


class _LabAxis:
    """A lab's own driver, as a plugin would ship it."""

    def __init__(self, gain: float, limits: SoftLimits) -> None:
        self.gain, self.limits = gain, limits


def lab_factory(sec, *, limits, clock=None, name="turntable"):
    axis = _LabAxis(sec.float("gain"), limits)
    sec.finish()
    return axis


def _fake_entry_points(monkeypatch, value: str) -> None:
    ep = metadata.EntryPoint(name="lab-drive", value=value, group=registry.GROUP)
    real = metadata.entry_points

    def entry_points(**kw):
        if kw.get("group") == registry.GROUP:
            return metadata.EntryPoints([ep])
        return real(**kw)

    monkeypatch.setattr(metadata, "entry_points", entry_points)


def test_entry_point_driver_is_discovered(monkeypatch):
    _fake_entry_points(monkeypatch, f"{__name__}:lab_factory")
    assert registry.available()["lab-drive"] == f"{__name__}:lab_factory"
    assert "zaber" in registry.available()  # built-ins stay
    data = sim_data()
    data["turntable"] = {"driver": "lab-drive", "gain": 2.5}
    rig = parse_rig(data, file="lab.toml")
    axis = rig.build("turntable")
    assert isinstance(axis, _LabAxis) and axis.gain == 2.5
    assert axis.limits == SoftLimits(-170.0, 170.0)
    data["turntable"]["gian"] = 1
    with pytest.raises(ConfigError, match=r"lab\.toml: unknown key turntable\.gian"):
        parse_rig(data, file="lab.toml")


def test_broken_plugin_is_a_config_error(monkeypatch):
    _fake_entry_points(monkeypatch, "no_such_module_xyz:factory")
    data = sim_data()
    data["turntable"] = {"driver": "lab-drive"}
    with pytest.raises(
        ConfigError, match=r"turntable.driver: driver 'lab-drive' .* failed to load"
    ):
        parse_rig(data, file="lab.toml")
