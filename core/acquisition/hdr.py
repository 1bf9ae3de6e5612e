"""Raw brackets to linear HDR radiance: decode, merge, bin to RGB, OpenEXR files.

Pipeline of one bracket
-----------------------
1. :func:`read_raw` decodes a raw file with rawpy and copies ``raw_image_visible``
   *before anything else* (LibRaw's postprocessing reuses that buffer); each photosite's
   linear signal is ``(raw − black[colour]) / (white − black[colour])``, a fraction of
   the sensor's range, no demosaicing, no white balance, no gamma.
2. :func:`merge_bracket` combines the frames per photosite by inverse-variance weighting
   (Granados et al. 2010, Hasinoff et al. 2010; docs/reference-facts.md): ``x̂ = Σ wᵢ sᵢ/tᵢ / Σ wᵢ``
   with ``wᵢ = tᵢ² / (g·tᵢ·x̂ + σr²)``, started with ``sᵢ`` in place of ``tᵢ·x̂`` and
   iterated twice. Near-saturated samples get weight 0; samples at or below zero are kept
   (dropping them would bias dark pixels upwards). A photosite saturated in every frame
   is NaN.
3. The merged mosaic is binned 2×2 into an RGB image of half the resolution: red and
   blue from their photosite, green the mean of the two green ones. Demosaicing would
   invent values between photosites; binning keeps every value a measurement.

Pixel grid of the HDR image
---------------------------
A binned pixel ``(c, r)`` covers raw photosites ``2c, 2c+1`` × ``2r, 2r+1``; its centre is
at raw coordinates ``(2c + 0.5, 2r + 0.5)``. :func:`binned_camera` gives the pinhole
camera of that grid (``f/2``, ``(c − 0.5)/2``), which the binning geometry must use. The
colours of one binned pixel come from photosites up to one raw pixel apart, which is
below the geometry's accuracy for a sphere of a hundred pixels or more.

Units: radiance is linear signal (fraction of the sensor range) per second of exposure,
float32, shape (H, W, 3) — "signal units per second". The radiometric calibration
(:mod:`core.acquisition.radiometry`) turns it into BRDF values.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.acquisition.bench import PinholeCamera
from core.atomic import fsync_dir
from core.compiled import kernel as compiled_kernel
from core.errors import ConfigError, FormatError

#: Samples at or above this fraction of the range count as saturated (weight 0). Real
#: sensors leave linearity a little before the white level.
SATURATION = 0.95

_LETTER_TO_CHANNEL = {"R": 0, "G": 1, "B": 2}


@dataclass(frozen=True)
class NoiseModel:
    """Noise of the linear signal, in fractions of the sensor range.

    Parameters
    ----------
    gain_e_per_dn : float
        Electrons per DN (shot noise: variance ``signal_dn / gain`` DN²).
    read_noise_e : float
        Read noise, electrons (standard deviation).
    range_dn : float
        White minus black level, DN.

    Notes
    -----
    ``var(s) = g·s + σr²`` with ``g = 1/(gain·range)`` and ``σr² = ((read/gain)² + 1/12)/range²``
    (the 1/12 DN² of rounding keeps the weights finite for a noiseless sensor).
    """

    gain_e_per_dn: float = 2.0
    read_noise_e: float = 3.0
    range_dn: float = 16383 - 512

    @property
    def shot(self) -> float:
        """``g``: shot-noise variance per unit signal."""
        return 1.0 / (self.gain_e_per_dn * self.range_dn)

    @property
    def read_var(self) -> float:
        """``σr²``: read noise plus quantisation (1/12 DN²) variance, signal units²."""
        read_dn = self.read_noise_e / self.gain_e_per_dn
        return (read_dn**2 + 1.0 / 12.0) / self.range_dn**2

    @classmethod
    def from_metadata(cls, meta: Mapping[str, object]) -> NoiseModel:
        """From a camera's :meth:`metadata` (``gain_e_per_dn``, ``read_noise_e``, levels)."""
        black = float(meta.get("black_level", 512))  # type: ignore[arg-type]
        white = float(meta.get("white_level", 16383))  # type: ignore[arg-type]
        return cls(
            gain_e_per_dn=float(meta.get("gain_e_per_dn", 2.0)),  # type: ignore[arg-type]
            read_noise_e=float(meta.get("read_noise_e", 3.0)),  # type: ignore[arg-type]
            range_dn=max(white - black, 1.0),
        )


@dataclass(frozen=True)
class RawImage:
    """One decoded raw frame.

    Attributes
    ----------
    signal : ndarray, shape (H, W), float32
        Linear signal per photosite, fraction of the range (1 = white level).
    colours : ndarray, shape (H, W), int8
        Colour of each photosite: 0 red, 1 green, 2 blue.
    exposure_s : float
        Exposure time, seconds.
    path : Path
    """

    signal: np.ndarray
    colours: np.ndarray
    exposure_s: float
    path: Path


def read_raw(path: str | os.PathLike, *, exposure_s: float | None = None) -> RawImage:
    """Decode a raw file to linear signal per photosite.

    Parameters
    ----------
    path : path-like
        DNG or any raw format LibRaw reads.
    exposure_s : float, keyword-only
        Exposure time the camera reported; default: the file's own (``shutter_speed``).

    Raises
    ------
    FormatError
        The file is missing, not a raw file LibRaw can read, not a Bayer sensor, or has no
        exposure time; the message names the file.
    """
    import rawpy  # imported here: only acquisition needs LibRaw

    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: raw file missing")
    try:
        with rawpy.imread(str(path)) as raw:
            # Copy first: postprocess() and friends overwrite this buffer.
            mosaic = np.array(raw.raw_image_visible, dtype=np.float32, copy=True)
            colour_idx = np.array(raw.raw_colors_visible, copy=True)
            black = np.asarray(raw.black_level_per_channel, dtype=np.float32)
            white = float(raw.white_level)
            desc = raw.color_desc.decode("ascii", errors="replace")
            shutter = float(raw.other.shutter_speed)
    except (rawpy.LibRawError, OSError, ValueError) as err:
        raise FormatError(f"{path}: not a readable raw file ({type(err).__name__})") from None
    t = float(exposure_s) if exposure_s is not None else shutter
    if not (math.isfinite(t) and t > 0):
        raise FormatError(f"{path}: raw file has no exposure time")
    try:
        lut = np.array([_LETTER_TO_CHANNEL[c] for c in desc[: len(black)]], dtype=np.int8)
    except KeyError:
        raise FormatError(f"{path}: not an RGB Bayer sensor (colours {desc!r})") from None
    if np.all(black == black[0]):  # one black level (the usual case): no per-photosite gather
        span = np.maximum(np.float32(white) - black[0], np.float32(1.0))
        mosaic -= black[0]
        mosaic /= span  # in place: the same float32 rounding as the per-photosite division
        signal = mosaic
    else:
        black_px = black[colour_idx]
        span_px = np.maximum(white - black_px, 1.0)
        signal = ((mosaic - black_px) / span_px).astype(np.float32, copy=False)
    return RawImage(signal, lut[colour_idx], t, path)


def merge_bracket(
    frames: Sequence[RawImage],
    *,
    noise: NoiseModel | None = None,
    saturation: float = SATURATION,
    iterations: int = 2,
) -> np.ndarray:
    """Inverse-variance merge of a bracket, per photosite.

    Parameters
    ----------
    frames : sequence of RawImage
        Same sensor and size; any exposure order.
    noise : NoiseModel, keyword-only
        Shot and read noise (defaults: the simulated camera's).
    saturation : float, keyword-only
        Samples with ``s ≥ saturation`` are ignored.
    iterations : int, keyword-only
        Re-weightings with the current estimate after the first pass (docs/reference-facts.md: 2).

    Returns
    -------
    ndarray, shape (H, W), float32
        Radiance, signal per second; NaN where every frame is saturated.
    """
    if not frames:
        raise ConfigError("an HDR bracket needs at least one frame")
    shape = frames[0].signal.shape
    if any(f.signal.shape != shape for f in frames):
        raise FormatError(f"{frames[0].path}: frames of one bracket differ in size")
    noise = noise or NoiseModel()
    g, r2 = noise.shot, noise.read_var
    estimate: np.ndarray | None = None
    for _ in range(iterations + 1):
        num = np.zeros(shape, dtype=np.float64)
        den = np.zeros(shape, dtype=np.float64)
        for f in frames:
            s, t = f.signal, f.exposure_s
            expected = np.maximum(s if estimate is None else estimate * t, 0.0)
            w = (t * t) / (g * expected + r2)
            w = np.where(s < saturation, w, 0.0)
            num += w * (s / t)
            den += w
        with np.errstate(invalid="ignore", divide="ignore"):
            estimate = np.where(den > 0, num / den, np.nan)
    assert estimate is not None
    return estimate.astype(np.float32)


def merge_binned(
    frames: Sequence[RawImage],
    *,
    noise: NoiseModel | None = None,
    saturation: float = SATURATION,
    iterations: int = 2,
) -> np.ndarray:
    """``bin_rgb(merge_bracket(frames, ...), frames[0].colours)``: the bracket's HDR RGB image.

    With numba (and ``BRDFLAB_NUMBA`` not ``0``) one compiled pass,
    :func:`core.acquisition._hdr_kernel.merge_bin`, bit for bit the same (a 5-frame 5 Mpx bracket:
    ~0.1 s against ~0.6 s, docs/benchmarks.md).

    Returns
    -------
    ndarray, shape (H // 2, W // 2, 3), float32
    """
    if not frames:
        raise ConfigError("an HDR bracket needs at least one frame")
    kernel = compiled_kernel("acquisition._hdr_kernel")
    if kernel is None:
        return bin_rgb(
            merge_bracket(frames, noise=noise, saturation=saturation, iterations=iterations),
            frames[0].colours,
        )
    shape = frames[0].signal.shape
    if any(f.signal.shape != shape for f in frames):
        raise FormatError(f"{frames[0].path}: frames of one bracket differ in size")
    block = _bayer_block(frames[0].colours)
    sites = np.array(
        [np.flatnonzero(block == 0)[0], *np.flatnonzero(block == 1), np.flatnonzero(block == 2)[0]],
        dtype=np.int64,
    )
    noise = noise or NoiseModel()
    signals = np.stack([np.asarray(f.signal, dtype=np.float32) for f in frames])
    times = np.array([f.exposure_s for f in frames], dtype=np.float64)
    out = np.empty((shape[0] // 2, shape[1] // 2, 3), dtype=np.float32)
    kernel.merge_bin(
        signals, times, float(noise.shot), float(noise.read_var), np.float32(saturation),
        int(iterations), sites, out,
    )  # fmt: skip
    return out


def _bayer_block(colours: np.ndarray) -> np.ndarray:
    """The 2×2 colours (0/1/2, flattened) of a Bayer mosaic; FormatError if not one."""
    block = np.asarray(colours[:2, :2]).ravel()
    if sorted(block.tolist()) != [0, 1, 1, 2]:
        raise FormatError(f"not a Bayer pattern: 2×2 colours {block.tolist()}")
    return block


def bin_rgb(mosaic: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """Bin a Bayer mosaic 2×2 into RGB at half resolution.

    Parameters
    ----------
    mosaic : ndarray, shape (H, W)
        Per-photosite values (an odd last row or column is dropped).
    colours : ndarray, shape (H, W), int
        0/1/2 per photosite; every 2×2 block must hold one red, two greens and one blue.

    Returns
    -------
    ndarray, shape (H // 2, W // 2, 3), float32
        NaN propagates: a channel is NaN when any of its photosites is.
    """
    h, w = (mosaic.shape[0] // 2) * 2, (mosaic.shape[1] // 2) * 2
    block = _bayer_block(colours)
    m = np.asarray(mosaic, dtype=np.float32)[:h, :w]
    sites = [m[i // 2 :: 2, i % 2 :: 2] for i in range(4)]
    out = np.empty((h // 2, w // 2, 3), dtype=np.float32)
    greens = [sites[i] for i in range(4) if block[i] == 1]
    out[..., 0] = sites[int(np.flatnonzero(block == 0)[0])]
    out[..., 1] = 0.5 * (greens[0] + greens[1])
    out[..., 2] = sites[int(np.flatnonzero(block == 2)[0])]
    return out


def binned_camera(camera: PinholeCamera) -> PinholeCamera:
    """The pinhole camera of the 2×2-binned pixel grid of :func:`bin_rgb`.

    Binned pixel ``c`` has its centre at raw coordinate ``2c + 0.5``, so ``u' = (u − 0.5)/2``:
    focal lengths halve and the principal point moves to ``(c − 0.5)/2``. Same pose.
    """
    return PinholeCamera(
        camera.fx / 2,
        camera.fy / 2,
        (camera.cx - 0.5) / 2,
        (camera.cy - 0.5) / 2,
        camera.width // 2,
        camera.height // 2,
        camera.rotation,
        camera.translation,
    )


@dataclass(frozen=True)
class HdrImage:
    """A merged bracket.

    Attributes
    ----------
    radiance : ndarray, shape (H, W, 3), float32
        Signal per second on the binned grid; NaN where saturated in every frame.
    exposures_s : tuple of float
    meta : dict
        JSON-able provenance (raw files, noise model, ...), stored in the EXR header.
    """

    radiance: np.ndarray
    exposures_s: tuple[float, ...]
    meta: dict[str, Any] = field(default_factory=dict)


def hdr_from_raws(
    paths: Sequence[str | os.PathLike],
    *,
    exposures_s: Sequence[float] | None = None,
    noise: NoiseModel | None = None,
    saturation: float = SATURATION,
) -> HdrImage:
    """Decode, merge and bin a bracket of raw files (see the module notes).

    Parameters
    ----------
    paths : sequence of path-like
    exposures_s : sequence of float, keyword-only
        The camera's reported exposure times (default: the files' own).
    noise, saturation : keyword-only
        See :func:`merge_bracket`.
    """
    if exposures_s is not None and len(exposures_s) != len(paths):
        raise ConfigError("one exposure time per raw file")
    frames = [
        read_raw(p, exposure_s=None if exposures_s is None else exposures_s[i])
        for i, p in enumerate(paths)
    ]
    rgb = merge_binned(frames, noise=noise, saturation=saturation)
    noise = noise or NoiseModel()
    return HdrImage(
        rgb,
        tuple(f.exposure_s for f in frames),
        {
            "raw": [Path(p).name for p in paths],
            "exposures_s": [f.exposure_s for f in frames],
            "noise": {
                "gain_e_per_dn": noise.gain_e_per_dn,
                "read_noise_e": noise.read_noise_e,
                "range_dn": noise.range_dn,
            },
            "saturation": saturation,
            "units": "linear signal per second (fraction of sensor range / s)",
            "grid": "2x2-binned Bayer",
        },
    )


# ---------------------------------------------------------------------------------------------
# OpenEXR files

#: Header attribute holding the JSON metadata.
EXR_META_KEY = "brdflab"


def write_exr(
    path: str | os.PathLike, radiance: np.ndarray, *, meta: Mapping[str, Any] | None = None
) -> Path:
    """Write float32 RGB radiance as OpenEXR, atomically (temporary name, fsync, rename).

    Parameters
    ----------
    path : path-like
        Target ``.exr``; the folder must exist.
    radiance : ndarray, shape (H, W, 3)
        Stored as float32 (float16 overflows above 65504).
    meta : mapping, keyword-only
        JSON-able; stored as one string attribute :data:`EXR_META_KEY`.
    """
    import OpenEXR

    path = Path(path)
    rgb = np.ascontiguousarray(radiance, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"radiance must have shape (H, W, 3), got {rgb.shape}")
    header = {
        # Uncompressed: ZIP saves ~1 % of a photo (its background is sensor noise) and costs
        # 0.2 s at 5 Mpx (docs/benchmarks.md). Readers take any compression.
        "compression": OpenEXR.NO_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        EXR_META_KEY: json.dumps(dict(meta or {}), allow_nan=False),
    }
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}.exr")
    try:
        OpenEXR.File(header, {"RGB": rgb}).write(str(tmp))
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as err:
        raise FormatError(f"{path}: cannot write EXR ({err})") from None
    finally:
        tmp.unlink(missing_ok=True)
    fsync_dir(path.parent)
    return path


def read_exr(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, Any]]:
    """Read an EXR written by :func:`write_exr`.

    Returns
    -------
    radiance : ndarray, shape (H, W, 3), float32
    meta : dict

    Raises
    ------
    FormatError
        Missing, truncated or foreign file (no RGB float channels); names the file.
    """
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: EXR file missing")
    try:
        f = OpenEXR.File(str(path))
        channels = f.channels()
        header = f.header()
        if "RGB" in channels:
            rgb = np.asarray(channels["RGB"].pixels)
        else:
            rgb = np.stack([np.asarray(channels[c].pixels) for c in "RGB"], axis=-1)
    except (RuntimeError, OSError, KeyError, ValueError) as err:
        raise FormatError(f"{path}: not a readable EXR image ({err})") from None
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise FormatError(f"{path}: expected an RGB image, got shape {rgb.shape}")
    try:
        meta = json.loads(header.get(EXR_META_KEY, "{}"))
    except (TypeError, json.JSONDecodeError) as err:
        raise FormatError(f"{path}: bad brdflab metadata in the EXR header ({err})") from None
    return rgb.astype(np.float32, copy=False), meta


# ---------------------------------------------------------------------------------------------
# Choosing exposures


def ladder(shortest_s: float, longest_s: float, *, ratio: float = 4.0) -> tuple[float, ...]:
    """A fixed geometric ladder from ``shortest_s`` up to at least ``longest_s``.

    Parameters
    ----------
    shortest_s, longest_s : float
        Seconds, ``0 < shortest ≤ longest``.
    ratio : float, keyword-only
        Factor between neighbours (4 = two stops), > 1.

    Returns
    -------
    tuple of float
        Increasing; the last one is ``≥ longest_s`` (or equal when ``shortest == longest``).
    """
    if not (0 < shortest_s <= longest_s) or not ratio > 1:
        raise ConfigError(
            f"exposure ladder needs 0 < shortest <= longest and ratio > 1, got "
            f"{shortest_s:g}, {longest_s:g}, {ratio:g}"
        )
    n = max(1, math.ceil(math.log(longest_s / shortest_s) / math.log(ratio) - 1e-9) + 1)
    return tuple(float(shortest_s * ratio**i) for i in range(n))


def choose_exposures(
    radiance: np.ndarray,
    *,
    region: np.ndarray | None = None,
    dark_region: np.ndarray | None = None,
    noise: NoiseModel | None = None,
    highest: float = 0.8,
    dark_percentile: float = 5.0,
    dark_snr: float = 10.0,
    ratio: float = 4.0,
    limits_s: tuple[float, float] = (1e-5, 30.0),
    max_frames: int = 8,
) -> tuple[float, ...]:
    """Exposures for a bracket from a metering estimate of the scene's radiance.

    The shortest exposure puts the brightest pixel of ``region`` at ``highest`` of the range
    (nothing saturated); the longest lifts the dark regions — the ``dark_percentile`` of the
    region's positive radiance — to a signal-to-noise ratio of ``dark_snr`` (above the
    noise floor); a geometric ladder with ``ratio`` joins them.

    Parameters
    ----------
    radiance : ndarray, any shape
        Signal per second, e.g. from :func:`meter` or a merged bracket (NaN ignored).
    region : ndarray of bool, keyword-only
        Which values must not saturate (the whole sphere); default all.
    dark_region : ndarray of bool, keyword-only
        Which values the dark percentile is taken over (e.g. the pixels the binning uses,
        lit and seen above the grazing limit); default ``region``.
    noise : NoiseModel, keyword-only
    highest, dark_percentile, dark_snr, ratio : float, keyword-only
    limits_s : (float, float), keyword-only
        The camera's shortest and longest exposure.
    max_frames : int, keyword-only
        At most this many frames; the longest exposure gives way first.

    Returns
    -------
    tuple of float
        Increasing exposure times, seconds.
    """
    noise = noise or NoiseModel()
    values = np.asarray(radiance, dtype=np.float64)

    def pick(mask: np.ndarray | None) -> np.ndarray:
        x = (
            values
            if mask is None
            else values[np.broadcast_to(np.asarray(mask, bool), values.shape)]
        )
        return x[np.isfinite(x) & (x > 0)]

    x = pick(region)
    d = x if dark_region is None else pick(dark_region)
    if x.size == 0 or d.size == 0:
        raise ConfigError("metering found no light on the sphere; check the light and the view")
    lo, hi = limits_s
    shortest = float(np.clip(highest / x.max(), lo, hi))
    dark = float(np.percentile(d, dark_percentile))
    # Signal s with s / sqrt(g·s + σr²) = snr: s = snr²·(g + sqrt(g² + 4σr²/snr²))/2.
    g, r2 = noise.shot, noise.read_var
    s_needed = dark_snr**2 * (g + math.sqrt(g * g + 4 * r2 / dark_snr**2)) / 2
    longest = float(np.clip(s_needed / dark, shortest, hi))
    steps = ladder(shortest, longest, ratio=ratio)[:max_frames]
    return tuple(min(t, hi) for t in steps)


def meter(
    capture: Callable[[float], np.ndarray],
    *,
    start_s: float = 0.01,
    region: np.ndarray | None = None,
    saturation: float = SATURATION,
    low: float = 0.05,
    limits_s: tuple[float, float] = (1e-5, 30.0),
    tries: int = 8,
) -> np.ndarray:
    """Metering: shoot until the brightest pixel of ``region`` is neither clipped nor dim.

    Parameters
    ----------
    capture : callable
        ``capture(t) -> signal`` (linear fraction of the range, any shape), e.g. a single
        raw frame decoded with :func:`read_raw`; the scan passes the camera in this way,
        so this module does no device I/O.
    start_s : float, keyword-only
        First exposure.
    region : ndarray of bool, keyword-only
    saturation, low : float, keyword-only
        Accept a shot whose maximum lies in ``[low, saturation)``; otherwise scale the
        exposure (×1/8 when clipped, towards 0.5 when dim) and shoot again.
    limits_s : (float, float), keyword-only
    tries : int, keyword-only

    Returns
    -------
    ndarray
        Radiance estimate (signal per second), same shape as the capture.
    """
    lo, hi = limits_s
    t = float(np.clip(start_s, lo, hi))
    for _ in range(tries):
        s = np.asarray(capture(t), dtype=np.float64)
        vals = s[region] if region is not None else s
        peak = float(np.nanmax(vals)) if vals.size else 0.0
        if peak >= saturation and t > lo:
            t = max(t / 8, lo)
        elif peak < low and t < hi:
            t = min(t * (0.5 / max(peak, 1e-6)), hi)
        else:
            return s / t
    return s / t
