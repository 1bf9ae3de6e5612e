"""Write a Bayer mosaic as a DNG raw file with pidng, the way a camera would.

The mosaic is stored uncompressed at 16 bits per sample with the sensor's black and white
levels in the tags (a 14-bit sensor writes ``WhiteLevel = 16383``): pidng's 14-bit packing
fails for widths that are not a multiple of its block, and rawpy reads 16-bit DNG back bit
for bit. Tags written: size, CFA pattern, black and white level, ExposureTime, ISO, make,
model, serial, date. (pidng 4 cannot write an EXIF sub-IFD, so ISO lives in the main IFD,
where libraw does not look; the camera's :class:`~devices.protocols.RawFrame` carries it.)
"""

from __future__ import annotations

import datetime as dt
from fractions import Fraction
from pathlib import Path

import numpy as np
from pidng.core import RAW2DNG
from pidng.defs import CalibrationIlluminant, Orientation, PhotometricInterpretation
from pidng.dng import DNGTags, Tag

from core.acquisition.binning import BAYER
from core.atomic import atomic_write

from ..errors import DeviceError

#: CFA patterns by name: the colour (0 red, 1 green, 2 blue) of the 2×2 block, row-major
#: (the binning's table, which models each colour's photosites).
CFA_PATTERNS = BAYER

#: LibRaw refuses raws with a side shorter than this, so none are written.
MIN_SIDE = 22

#: Exposure times are written as rationals with at most this denominator (1 µs steps).
EXPOSURE_DENOMINATOR = 1_000_000


def exposure_fraction(seconds: float) -> Fraction:
    """The rational ExposureTime a DNG stores for ``seconds`` (1/250 stays 1/250)."""
    frac = Fraction(float(seconds)).limit_denominator(EXPOSURE_DENOMINATOR)
    if frac <= 0:
        frac = Fraction(1, EXPOSURE_DENOMINATOR)
    return frac


def write_dng(
    path: str | Path,
    mosaic: np.ndarray,
    *,
    exposure_s: float,
    black_level: int,
    white_level: int,
    cfa: str = "RGGB",
    iso: int = 100,
    make: str = "brdflab",
    model: str = "simulated camera",
    serial: str = "",
    when: dt.datetime | None = None,
) -> Path:
    """Write ``mosaic`` as a DNG at ``path`` atomically (temporary file, then rename).

    Parameters
    ----------
    path : path-like
        Target file (``.dng``); its folder must exist.
    mosaic : ndarray, shape (H, W), uint16
        Raw sensor values in DN, black level included.
    exposure_s : float, keyword-only
        Exposure time in seconds (stored as a rational, see :func:`exposure_fraction`).
    black_level, white_level : int, keyword-only
        The sensor's black level and saturation level in DN.
    cfa : str, keyword-only
        A key of :data:`CFA_PATTERNS`.
    iso, make, model, serial, when : keyword-only
        Metadata tags; ``when`` defaults to now.

    Returns
    -------
    Path
    """
    mosaic = np.asarray(mosaic)
    if mosaic.ndim != 2 or mosaic.dtype != np.uint16:
        raise ValueError(f"mosaic must be a 2-D uint16 array, got {mosaic.dtype} {mosaic.shape}")
    if cfa not in CFA_PATTERNS:
        raise ValueError(f"unknown CFA pattern {cfa!r}; known: {', '.join(CFA_PATTERNS)}")
    height, width = mosaic.shape
    if min(height, width) < MIN_SIDE:
        raise ValueError(
            f"LibRaw reads no raw smaller than {MIN_SIDE} px a side, got {width}×{height}"
        )
    frac = exposure_fraction(exposure_s)
    stamp = (when or dt.datetime.now()).strftime("%Y:%m:%d %H:%M:%S")
    tags = DNGTags()
    for tag, value in (
        (Tag.ImageWidth, width),
        (Tag.ImageLength, height),
        (Tag.TileWidth, width),
        (Tag.TileLength, height),
        (Tag.Orientation, Orientation.Horizontal),
        (Tag.PhotometricInterpretation, PhotometricInterpretation.Color_Filter_Array),
        (Tag.SamplesPerPixel, 1),
        (Tag.BitsPerSample, 16),
        (Tag.CFARepeatPatternDim, [2, 2]),
        (Tag.CFAPattern, list(CFA_PATTERNS[cfa])),
        (Tag.BlackLevel, int(black_level)),
        (Tag.WhiteLevel, int(white_level)),
        (Tag.ExposureTime, [[frac.numerator, frac.denominator]]),
        (Tag.PhotographicSensitivity, int(iso)),
        # A neutral colour model: the raw is what matters, but raw converters want one.
        (
            Tag.ColorMatrix1,
            [[1, 1], [0, 1], [0, 1], [0, 1], [1, 1], [0, 1], [0, 1], [0, 1], [1, 1]],
        ),
        (Tag.CalibrationIlluminant1, CalibrationIlluminant.D65),
        (Tag.AsShotNeutral, [[1, 1], [1, 1], [1, 1]]),
        (Tag.Make, make),
        (Tag.Model, model),
        (Tag.UniqueCameraModel, f"{make} {model}"),
        (Tag.DateTime, stamp),
    ):
        tags.set(tag, value)
    if serial:
        tags.set(Tag.CameraSerialNumber, serial)
    writer = RAW2DNG()
    writer.options(tags, path="", compress=False)
    buf = writer.convert(np.ascontiguousarray(mosaic))
    try:
        return atomic_write(path, bytes(buf))
    except Exception as err:
        raise DeviceError(f"cannot write raw file: {err}") from err
