"""Checking model parameters: every constructor validates through these helpers.

They raise :class:`core.errors.ConfigError` with a message that names the parameter, so a
bad ``--param`` on the command line ends in one clear line. Values come in as Python
numbers or sequences (the registry has already parsed command-line strings).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from core.errors import ConfigError


def scalar(value: object, name: str, *, lo: float = -np.inf, hi: float = np.inf) -> float:
    """A finite float in ``[lo, hi]``."""
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(x) or not lo <= x <= hi:
        raise ConfigError(f"{name} must be in [{lo:g}, {hi:g}], got {x:g}")
    return x


def rgb(value: object, name: str, *, lo: float = 0.0, hi: float = np.inf) -> np.ndarray:
    """A float or three floats (R, G, B), each in ``[lo, hi]``; returns shape (3,)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number or 3 numbers (R,G,B), got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ConfigError(f"{name} must be a number or 3 numbers (R,G,B), got {value!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr < lo) or np.any(arr > hi):
        raise ConfigError(f"{name} must lie in [{lo:g}, {hi:g}] per channel, got {_fmt(arr)}")
    arr.setflags(write=False)
    return arr


def choice(value: object, name: str, options: Iterable[str]) -> str:
    """One of ``options`` (case-insensitive, ``_`` read as ``-``)."""
    options = tuple(options)
    text = str(value).strip().lower().replace("_", "-")
    if text not in options:
        raise ConfigError(f"{name} must be one of {', '.join(options)}; got {value!r}")
    return text


def jsonable(value: np.ndarray | float) -> list[float] | float:
    """A parameter as ``params()`` reports it: a float, or a list when channels differ."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0 or np.all(arr == arr.flat[0]):
        return float(arr.flat[0])
    return [float(x) for x in arr]


def _fmt(arr: np.ndarray) -> str:
    return ",".join(f"{x:g}" for x in arr)
