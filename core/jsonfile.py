"""Reading the JSON files brdflab writes (sessions, calibrations), with one-line errors.

Both ``session.json`` and a ``calibration.json`` are plain data a user may edit by hand; every
way such a file can be wrong ends in a :class:`core.errors.FormatError` that names the file
and, where it can, the key. One reader and a few field checks serve both.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from core.errors import FormatError


def read_json_object(path: str | os.PathLike, *, what: str = "file") -> dict[str, Any]:
    """The JSON object in ``path``.

    Parameters
    ----------
    path : path-like
    what : str, keyword-only
        What the file should be, for the message (``"a brdflab session file"``).

    Raises
    ------
    FormatError
        Unreadable, not UTF-8, not valid JSON (line and column given), or not a JSON object.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise FormatError(f"{path}: not UTF-8 text") from None
    except OSError as err:
        raise FormatError(f"{path}: cannot read ({err.strerror or err})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise FormatError(
            f"{path}: not valid JSON (line {err.lineno}, column {err.colno}: {err.msg})"
        ) from None
    if not isinstance(data, dict):
        raise FormatError(f"{path}: not {what} (a JSON object expected)")
    return data


def numbers(value: Any, *, where: str, positive: bool = False, empty: bool = True) -> list[float]:
    """A JSON list of finite numbers (strictly positive with ``positive``) as floats.

    Raises
    ------
    FormatError
        Not a list, an entry that is not a finite number, or an empty list when ``empty`` is
        False; the message starts with ``where``.
    """
    if not isinstance(value, list) or (not empty and not value):
        raise FormatError(f"{where}: expected a list of numbers, got {_short(value)}")
    out = []
    for v in value:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if not ok or (positive and v <= 0):
            kind = "positive numbers" if positive else "finite numbers"
            raise FormatError(f"{where}: expected {kind}, got {_short(v)}")
        out.append(float(v))
    return out


def mapping(value: Any, *, where: str) -> Mapping[str, Any]:
    """``value`` when it is a JSON object, else a FormatError starting with ``where``."""
    if not isinstance(value, Mapping):
        raise FormatError(f"{where}: expected a JSON object, got {_short(value)}")
    return value


def _short(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (str, int, float, bool, type(None))) else None
    return text if text is not None and len(text) <= 40 else type(value).__name__
