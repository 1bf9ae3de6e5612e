"""Driver ``sim`` for the camera role: renders the virtual bench and writes real DNG raws.

What it photographs is what the rig would show: the sample sphere (a MERL ``.binary`` file
or an analytic material such as ``"ggx(roughness=0.2,fresnel=gold)"``), or the white
reference sphere when the stage has moved it into view, lit by the point light at the
turntable's **actual** arm angle (read from the turntable at every frame, so a scan that
forgot to wait for the move records the wrong light). Pixel radiance is ``f·E`` with
``E = I·cos θi/d²`` (:mod:`core.acquisition.sphere_render`); the sensor model (:mod:`.sensor`) adds
shot and read noise, black level and saturation, and :mod:`.dng` writes the file.

Calibration truth: the rig file describes the *nominal* bench; the optional ``[camera]`` keys
``true_arm_zero_offset_deg``, ``true_arm_tilt_deg = [tx, tz]`` and ``true_sphere_offset_mm = [x, y,
z]`` make the simulated camera render a bench that differs from it (:func:`true_bench`), as a real
rig does, so that calibration (:mod:`core.acquisition.calibration.procedure`) has something to find.
:attr:`SimCamera.bench` is that true bench.

Radiometric scale: a white diffuser (ρ = 1) facing the light at the arm's radius reaches
the white level in ``white_saturation_s`` seconds. :attr:`SimCamera.responsivity` is the
resulting linear signal per unit radiance per second.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from core import merl
from core.acquisition.bench import Bench, Sphere, SpherePixels, sphere_pixels
from core.acquisition.calibration.fits import adjusted_arm
from core.acquisition.sphere_render import BrdfFunction, pixel_means, render_sphere
from core.errors import BrdflabError, ConfigError
from core.materials.models.lambert import Lambert
from core.materials.models.registry import parse_spec

from ..errors import DeviceError
from ..protocols import Clock, RawFrame, SoftLimits
from ..settings import Section
from .charuco import CharucoSpec, render_charuco
from .dng import CFA_PATTERNS, exposure_fraction, write_dng
from .exposure import checked_exposure
from .sensor import SensorModel, cfa_colours, mosaic

#: What :func:`stage_view` and a ``view`` callable report: which sphere the camera sees.
VIEWS = ("sample", "reference", "none")

DEFAULT_MATERIAL = "ggx(roughness=0.2,fresnel=gold)"
#: Rays per photosite along each axis near the peak.
PIXEL_SAMPLES = 5
#: Photosites whose centre sees θh below this (degrees) are integrated over their area.
INTEGRATE_THETA_H_DEG = 2.0


def stage_view(
    position: Callable[[], float],
    *,
    sample_mm: float,
    reference_mm: float,
    tolerance_mm: float = 0.5,
) -> Callable[[], str]:
    """A ``view`` callable for :class:`SimCamera` from the sample changer's position.

    Parameters
    ----------
    position : callable
        Returns the stage's actual position in mm (e.g. ``stage.position``).
    sample_mm, reference_mm : float, keyword-only
        Positions that put the sample or the white reference in view.
    tolerance_mm : float, keyword-only
        How far from those positions a sphere still counts as in view; anywhere else the
        camera sees neither (``"none"``).
    """

    def view() -> str:
        at = float(position())
        if abs(at - sample_mm) <= tolerance_mm:
            return "sample"
        if abs(at - reference_mm) <= tolerance_mm:
            return "reference"
        return "none"

    return view


def load_material(spec: str) -> tuple[BrdfFunction, str]:
    """A BRDF function and a label for a material spec or a MERL ``.binary`` path.

    Analytic specs go through :func:`core.materials.models.registry.parse_spec`; a path (ending in
    ``.binary`` or naming an existing file) is read with :func:`core.merl.load` and looked
    up with trilinear interpolation, so the rendered sphere shows no bin edges.

    Raises
    ------
    ConfigError, FormatError
        Unknown model, bad parameter, missing or malformed file.
    """
    text = spec.strip()
    path = Path(text).expanduser()
    if text.endswith(".binary") or path.is_file():
        table = merl.load(path)
        return table.eval_trilinear, path.name
    material = parse_spec(text)
    return material.eval, repr(material)


class SimCamera:
    """A simulated raw camera looking at the virtual bench.

    Parameters
    ----------
    bench : core.acquisition.bench.Bench
        Camera (image size and intrinsics), sphere and light arm.
    material : str, keyword-only
        The sample: an analytic spec or a MERL ``.binary`` path (see :func:`load_material`).
    reference_albedo : float, keyword-only
        Albedo of the white reference sphere (Lambertian).
    sensor : SensorModel, keyword-only
        Levels and noise.
    cfa : str, keyword-only
        Bayer pattern, a key of :data:`devices.cameras.dng.CFA_PATTERNS`.
    iso : int, keyword-only
        Written to the files' metadata (the noise model does not depend on it).
    white_saturation_s : float, keyword-only
        Exposure at which a white diffuser facing the light at the arm radius saturates.
    seed : int, keyword-only
        Noise seed: the same seed and the same calls give the same frames.
    exposure_range_s : (float, float), keyword-only
        Shortest and longest exposure; requests are clamped, then rounded to 1 µs.
    arm_angle, view : callable, keyword-only
        See :meth:`link`.
    pixel_samples : int, keyword-only
        Rays per photosite along each axis where θh < ``integrate_theta_h_deg`` (module notes).
    integrate_theta_h_deg : float, keyword-only
    name, serial : str, keyword-only
    """

    def __init__(
        self,
        bench: Bench,
        *,
        material: str = DEFAULT_MATERIAL,
        reference_albedo: float = 0.99,
        sensor: SensorModel | None = None,
        cfa: str = "RGGB",
        iso: int = 100,
        white_saturation_s: float = 0.25,
        seed: int = 0,
        exposure_range_s: tuple[float, float] = (1e-5, 30.0),
        arm_angle: Callable[[], float] | None = None,
        view: Callable[[], str] | None = None,
        pixel_samples: int = PIXEL_SAMPLES,
        integrate_theta_h_deg: float = INTEGRATE_THETA_H_DEG,
        name: str = "camera",
        serial: str = "SIM-0001",
    ) -> None:
        if cfa not in CFA_PATTERNS:
            raise ConfigError(f"unknown CFA pattern {cfa!r}; known: {', '.join(CFA_PATTERNS)}")
        if not (white_saturation_s > 0):
            raise ConfigError("white_saturation_s must be positive")
        if int(pixel_samples) < 1:
            raise ConfigError(f"pixel_samples must be at least 1, got {pixel_samples}")
        if not (0 <= integrate_theta_h_deg <= 90):
            raise ConfigError(
                f"integrate_theta_h_deg must be within 0–90°, got {integrate_theta_h_deg}"
            )
        self.pixel_samples = int(pixel_samples)
        self.integrate_theta_h = math.radians(integrate_theta_h_deg)
        lo, hi = exposure_range_s
        if not (0 < lo <= hi):
            raise ConfigError(f"exposure range must be 0 < min <= max, got {exposure_range_s}")
        self.bench = bench
        self.material = material
        self.reference = Lambert(albedo=reference_albedo, name="white reference")
        self.sensor = sensor or SensorModel()
        self.cfa = cfa
        self.iso = int(iso)
        self.seed = int(seed)
        #: Seed each frame's noise from its file name instead of the frame count, so that a
        #: resumed scan re-shoots an angle with the same noise (bit-identical bins).
        self.noise_per_file = False
        self.exposure_range_s = (float(lo), float(hi))
        self.name = name
        self.serial = serial
        #: Radiant intensity of the light (arbitrary units; the responsivity absorbs them).
        self.intensity = 1.0
        full_radiance = self.intensity / (math.pi * bench.arm.radius**2)
        #: Linear signal (fraction of the sensor's range) per unit radiance per second.
        self.responsivity = 1.0 / (full_radiance * white_saturation_s)
        self._arm_angle = arm_angle
        self._view = view
        self._exposure_s = self.set_exposure(0.01)
        self._connected = False
        self._sample: BrdfFunction | None = None
        self._sample_label = ""
        self._frames = 0
        self._colours = cfa_colours(cfa, bench.camera.height, bench.camera.width)
        self._cache: tuple[tuple[float, str], np.ndarray] | None = None
        self._hits: SpherePixels | None = None
        if not _looks_like_path(material):
            load_material(material)  # an analytic spec is checked now, a file on connect

    # -- wiring ---------------------------------------------------------------------------
    def link(
        self,
        *,
        arm_angle: Callable[[], float] | None = None,
        view: Callable[[], str] | None = None,
    ) -> None:
        """Connect the camera to the rig's state.

        Parameters
        ----------
        arm_angle : callable, keyword-only
            Returns the light arm's actual angle in degrees, e.g. the turntable driver's
            ``position``. Read at every frame.
        view : callable, keyword-only
            Returns which sphere is in view, one of :data:`VIEWS` (see :func:`stage_view`).
            Without one the sample is always in view.
        """
        if arm_angle is not None:
            self._arm_angle = arm_angle
        if view is not None:
            self._view = view

    def set_material(self, spec: str) -> None:
        """Photograph another sample from now on (an analytic spec or a MERL path).

        Loads it at once when connected, so a bad spec fails here; the rendered picture
        cache is dropped (it is keyed by the light, not by the material).
        """
        was = self._connected
        self._connected = False
        self.material = spec
        self._cache = None
        self._sample, self._sample_label = None, ""
        if was:
            self.connect()

    # -- Camera protocol ------------------------------------------------------------------
    def connect(self) -> None:
        """Load the sample's material (idempotent)."""
        if self._connected:
            return
        try:
            self._sample, self._sample_label = load_material(self.material)
        except BrdflabError as err:
            raise DeviceError(
                f"{self.name}: cannot load material {self.material!r}: {err}"
            ) from err
        self._connected = True

    def close(self) -> None:
        """Nothing to release; the next capture needs :meth:`connect` again."""
        self._connected = False

    def set_exposure(self, seconds: float) -> float:
        """Set the exposure time; returns the time used (clamped, to the nearest 1 µs)."""
        value = checked_exposure(self.name, seconds)
        lo, hi = self.exposure_range_s
        self._exposure_s = float(exposure_fraction(min(max(value, lo), hi)))
        return self._exposure_s

    @property
    def exposure_s(self) -> float:
        """The exposure time the next frame uses."""
        return self._exposure_s

    def capture_bracket(
        self, exposures_s: Sequence[float], directory: Path, stem: str
    ) -> list[RawFrame]:
        """One DNG per exposure, ``directory/{stem}_{i}.dng``, in the order given.

        The light and the stage are read before every frame, as a real camera would
        photograph whatever the rig does meanwhile.
        """
        directory = Path(directory)
        if not directory.is_dir():
            raise DeviceError(f"{self.name}: raw folder {directory} does not exist")
        frames = []
        for i, seconds in enumerate(exposures_s):
            self.set_exposure(seconds)
            frames.append(self.capture(directory / f"{stem}_{i}.dng"))
        return frames

    def capture(self, path: Path) -> RawFrame:
        """One DNG at the current exposure, written to ``path``."""
        if not self._connected:
            raise DeviceError(f"{self.name}: not connected; call connect() first")
        if self._arm_angle is None:
            raise DeviceError(
                f"{self.name}: the simulated camera is not linked to the light arm; "
                "call link(arm_angle=turntable.position)"
            )
        angle = float(self._arm_angle())
        view = self._view() if self._view is not None else "sample"
        if view not in VIEWS:
            raise DeviceError(f"{self.name}: view callable returned {view!r}, not one of {VIEWS}")
        t = self._exposure_s
        linear = self.radiance_mosaic(angle, view) * (self.responsivity * t)
        key = zlib.crc32(Path(path).name.encode()) if self.noise_per_file else self._frames
        rng = np.random.default_rng([self.seed, key])
        raw = self.sensor.expose(linear, rng)
        written = write_dng(
            path,
            raw,
            exposure_s=t,
            black_level=self.sensor.black_level,
            white_level=self.sensor.white_level,
            cfa=self.cfa,
            iso=self.iso,
            model="simulated camera",
            serial=self.serial,
        )
        meta = {
            "frame": self._frames,
            "iso": self.iso,
            "black_level": self.sensor.black_level,
            "white_level": self.sensor.white_level,
            "cfa": self.cfa,
            # The truth behind the picture, which a real camera could not report.
            "sim_arm_angle_deg": angle,
            "sim_view": view,
        }
        self._frames += 1
        return RawFrame(written, t, meta)

    def metadata(self) -> Mapping[str, object]:
        """Model, serial, sensor size, levels, CFA pattern, noise and material."""
        cam = self.bench.camera
        return {
            "driver": "sim",
            "make": "brdflab",
            "model": "simulated camera",
            "serial": self.serial,
            "width": cam.width,
            "height": cam.height,
            "black_level": self.sensor.black_level,
            "white_level": self.sensor.white_level,
            "cfa": self.cfa,
            "iso": self.iso,
            "gain_e_per_dn": self.sensor.gain_e_per_dn,
            "read_noise_e": self.sensor.read_noise_e,
            "material": self._sample_label or self.material,
            "exposure_range_s": list(self.exposure_range_s),
        }

    def capture_charuco(
        self,
        path: Path,
        *,
        spec: CharucoSpec | None = None,
        rotation: np.ndarray,
        translation: np.ndarray,
        white_signal: float = 0.7,
    ) -> RawFrame:
        """A DNG of a ChArUco board posed in the world, for intrinsic calibration.

        Parameters
        ----------
        path : Path
            Target file.
        spec : CharucoSpec, keyword-only
            The board (default: 7 × 5 squares of 4 mm, which fills the sim rig's view at
            1 m).
        rotation, translation : keyword-only
            Board-to-world pose (see :func:`devices.cameras.charuco.facing_pose`).
        white_signal : float, keyword-only
            Linear signal of a perfect white at this exposure (1 = white level); the
            board's white squares reflect 85 %.
        """
        spec = spec or CharucoSpec()
        reflectance = render_charuco(
            self.bench.camera, spec, rotation=rotation, translation=translation
        )
        rng = np.random.default_rng([self.seed, self._frames])
        raw = self.sensor.expose(reflectance * white_signal, rng)
        written = write_dng(
            path,
            raw,
            exposure_s=self._exposure_s,
            black_level=self.sensor.black_level,
            white_level=self.sensor.white_level,
            cfa=self.cfa,
            iso=self.iso,
            model="simulated camera",
            serial=self.serial,
        )
        meta = {"frame": self._frames, "iso": self.iso, "sim_view": "charuco"}
        self._frames += 1
        return RawFrame(written, self._exposure_s, meta)

    # -- the picture ----------------------------------------------------------------------
    def radiance_mosaic(self, arm_angle_deg: float, view: str = "sample") -> np.ndarray:
        """Radiance behind each photosite's colour filter, shape (H, W), noise-free.

        Cached for the last (angle, view), so a bracket renders once.
        """
        key = (float(arm_angle_deg), view)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        cam = self.bench.camera
        if view == "none":
            image = np.zeros((cam.height, cam.width))
        else:
            if view == "sample":
                if self._sample is None:
                    raise DeviceError(f"{self.name}: not connected; call connect() first")
                brdf = self._sample
            else:
                brdf = self.reference.eval
            light = self.bench.arm.light_position(arm_angle_deg)
            if self._hits is None:  # the rig does not move: trace the rays once
                self._hits = sphere_pixels(cam, self.bench.sphere)
            out = render_sphere(
                cam, self.bench.sphere, light, brdf, intensity=self.intensity, hits=self._hits
            )
            radiance = out.radiance
            arm = self.bench.arm
            if self.pixel_samples > 1 or arm.diameter > 0:
                # cos θh = the half vector's z in the local frame; the light's extent moves
                # the half vector by up to half its angular radius
                h = out.wi + out.wo
                cos_h = h[:, 2] / np.maximum(np.linalg.norm(h, axis=1), 1e-300)
                reach = self.integrate_theta_h + arm.half_vector_blur
                near = np.flatnonzero(cos_h > math.cos(min(reach, 0.5 * math.pi)))
                if near.size:
                    radiance = radiance.copy()
                    radiance[near] = pixel_means(
                        cam,
                        self.bench.sphere,
                        light,
                        brdf,
                        out.pixels[near],
                        samples=self.pixel_samples,
                        intensity=self.intensity,
                        light_points=arm.light_points(arm_angle_deg),
                    )
            image = mosaic(out.pixels, radiance, self._colours)
        image.setflags(write=False)
        self._cache = (key, image)
        return image


def true_bench(
    nominal: Bench,
    *,
    arm_zero_offset_deg: float = 0.0,
    arm_tilt_deg: Sequence[float] = (0.0, 0.0),
    sphere_offset_mm: Sequence[float] = (0.0, 0.0, 0.0),
) -> Bench:
    """The bench as it really is: ``nominal`` with its sphere moved and its arm turned.

    The sphere centre moves by ``sphere_offset_mm`` (camera frame, mm); the arm's zero and axis turn
    as :func:`core.acquisition.calibration.fits.adjusted_arm` models them, and the arm pivots about
    the moved centre, so that a perfect calibration reproduces this bench exactly.
    """
    offset = np.asarray(sphere_offset_mm, dtype=float)
    sphere = Sphere(nominal.sphere.centre + offset, nominal.sphere.radius)
    arm = adjusted_arm(nominal.arm, arm_zero_offset_deg, tuple(arm_tilt_deg))
    return Bench(nominal.camera, sphere, arm.about(sphere.centre))


def _looks_like_path(spec: str) -> bool:
    text = spec.strip()
    return text.endswith(".binary") or "/" in text or "\\" in text or Path(text).is_file()


def from_settings(
    sec: Section,
    *,
    limits: SoftLimits | None = None,
    clock: Clock | None = None,
    name: str = "camera",
    geometry: Any = None,
) -> SimCamera:
    """Build the simulated camera from its ``[camera]`` table and the rig's geometry.

    Keys: ``material``, ``bayer``, ``black_level``, ``white_level``, ``gain_e_per_dn``,
    ``read_noise_e``, ``white_saturation_s``, ``iso``, ``seed``, ``min_exposure_s``,
    ``max_exposure_s``, ``pixel_samples``, ``integrate_theta_h_deg``, ``serial`` (see
    ``docs/devices.md``), and the calibration truth
    ``true_arm_zero_offset_deg``, ``true_arm_tilt_deg``, ``true_sphere_offset_mm`` (see the
    module notes; default 0). The turntable and stage are linked afterwards with
    :meth:`SimCamera.link`.
    """
    if geometry is None:
        raise sec.error(None, "the simulated camera needs the rig's [geometry]")
    material = sec.str("material", DEFAULT_MATERIAL)
    cfa = sec.str("bayer", "RGGB", choices=tuple(CFA_PATTERNS))
    black = sec.int("black_level", 512, min=0, max=65534)
    white = sec.int("white_level", 16383, min=1, max=65535)
    if white <= black:
        raise sec.error("white_level", f"expected more than black_level ({black}), got {white}")
    sensor = SensorModel(
        black_level=black,
        white_level=white,
        gain_e_per_dn=sec.float("gain_e_per_dn", 2.0, positive=True),
        read_noise_e=sec.float("read_noise_e", 3.0, min=0.0),
    )
    lo = sec.float("min_exposure_s", 1e-5, positive=True)
    hi = sec.float("max_exposure_s", 30.0, positive=True)
    if hi < lo:
        raise sec.error("max_exposure_s", f"expected at least min_exposure_s ({lo:g}), got {hi:g}")
    kwargs: dict[str, Any] = {
        "material": material,
        "reference_albedo": geometry.reference_albedo,
        "sensor": sensor,
        "cfa": cfa,
        "iso": sec.int("iso", 100, min=1, max=65535),
        "white_saturation_s": sec.float("white_saturation_s", 0.25, positive=True),
        "seed": sec.int("seed", 0, min=0),
        "exposure_range_s": (lo, hi),
        "pixel_samples": sec.int("pixel_samples", PIXEL_SAMPLES, min=1, max=64),
        "integrate_theta_h_deg": sec.float(
            "integrate_theta_h_deg", INTEGRATE_THETA_H_DEG, min=0.0, max=90.0
        ),
        "name": name,
        "serial": sec.str("serial", "SIM-0001"),
    }
    bench = true_bench(
        geometry.bench(),
        arm_zero_offset_deg=sec.float("true_arm_zero_offset_deg", 0.0, min=-30.0, max=30.0),
        arm_tilt_deg=sec.floats("true_arm_tilt_deg", (0.0, 0.0), length=2),
        sphere_offset_mm=sec.floats("true_sphere_offset_mm", (0.0, 0.0, 0.0), length=3),
    )
    sec.finish()
    try:
        return SimCamera(bench, **kwargs)
    except ConfigError as err:
        raise sec.error("material", str(err)) from None
