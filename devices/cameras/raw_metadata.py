"""Read what a raw file says about itself, with rawpy (LibRaw): exposure, levels, CFA.

Used by the tethered and gphoto2 cameras to learn the exposure a frame was actually taken
with, and by tests to check the simulated camera's DNGs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rawpy

from ..protocols import RawFrame

#: Raw file extensions the tethered camera and gphoto2 accept (lower case, with the dot).
RAW_EXTENSIONS = (".dng", ".nef", ".nrw", ".cr2", ".cr3", ".arw", ".raf", ".orf", ".rw2", ".pef")


def read_raw_metadata(path: str | Path) -> dict[str, object] | None:
    """Metadata of a raw file, or ``None`` if LibRaw cannot read it.

    Returns
    -------
    dict or None
        ``exposure_s`` (None when the file has no exposure time), ``iso`` (None when
        absent), ``width``, ``height``, ``black_level_per_channel``, ``white_level``,
        ``cfa`` (e.g. ``"RGGB"`` for a 2×2 Bayer sensor, else ``""``), ``timestamp``
        (ISO 8601, or None).
    """
    try:
        with rawpy.imread(str(path)) as raw:
            other = raw.other
            exposure = float(other.shutter_speed)
            iso = float(other.iso_speed)
            stamp = other.timestamp
            return {
                "exposure_s": exposure if exposure > 0 else None,
                "iso": iso if iso > 0 else None,
                "width": int(raw.sizes.width),
                "height": int(raw.sizes.height),
                "black_level_per_channel": [int(v) for v in raw.black_level_per_channel],
                "white_level": int(raw.white_level),
                "cfa": cfa_name(raw.raw_pattern, raw.color_desc),
                "timestamp": stamp.isoformat() if stamp and stamp.year > 1970 else None,
            }
    except (rawpy.LibRawError, OSError, ValueError):
        return None


def cfa_name(pattern: np.ndarray | None, color_desc: bytes) -> str:
    """``"RGGB"``-style name of a 2×2 CFA from rawpy's ``raw_pattern`` and ``color_desc``."""
    if pattern is None or np.shape(pattern) != (2, 2):
        return ""
    letters = color_desc.decode("ascii", errors="replace")
    return "".join(letters[int(i)] for i in np.asarray(pattern).ravel())


def frame_from_raw(path: Path, fallback_exposure_s: float, meta: dict[str, object]) -> RawFrame:
    """A RawFrame for a raw on disk: its own metadata where readable, else the fallback exposure.

    ``meta`` gains the raw's metadata and ``exposure_source`` ("raw" or "requested").
    """
    info = read_raw_metadata(path)
    exposure = fallback_exposure_s
    if info is not None:
        meta.update({k: v for k, v in info.items() if v is not None})
        if info["exposure_s"] is not None:
            exposure = float(info["exposure_s"])
    meta["exposure_source"] = "raw" if info and info["exposure_s"] else "requested"
    return RawFrame(path, exposure, meta)
