"""The exposure-time check every camera driver applies before using a requested time."""

from __future__ import annotations

import math

from ..errors import DeviceError


def checked_exposure(name: str, seconds: float) -> float:
    """``seconds`` as a float; a DeviceError naming camera ``name`` unless a positive time."""
    value = float(seconds)
    if not math.isfinite(value) or value <= 0:
        raise DeviceError(f"{name}: exposure must be a positive time, got {seconds!r}")
    return value
