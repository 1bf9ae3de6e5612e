"""Typed reads of a TOML table whose errors name the file and the key.

``Section(data, file="rig.toml", path="turntable").int("port")`` returns the value or raises
``ConfigError("rig.toml: turntable.port: expected an integer, got 'abc'")``. After reading,
:meth:`Section.finish` raises for every key that nothing read, so a typo is an error instead
of a silently ignored setting. Driver plugins read their settings through the same class.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from typing import Any

from core.errors import ConfigError

_MISSING: Any = object()


def _describe(value: object) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "a list"
    return f"{value!r} ({type(value).__name__})"


class Section:
    """One table of a configuration file, read key by key with validation.

    Parameters
    ----------
    data
        The parsed table.
    file
        Name of the file, used in messages.
    path
        Dotted path of this table in the file (``""`` for the top level).
    """

    def __init__(self, data: Mapping[str, Any], *, file: str, path: str = "") -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(
                f"{file}: {path or 'top level'}: expected a table, got {_describe(data)}"
            )
        self.data = dict(data)
        self.file = file
        self.path = path
        self._read: set[str] = set()

    # -- naming -------------------------------------------------------------------------------
    def where(self, key: str | None = None) -> str:
        """``file: path.key`` for messages."""
        dotted = ".".join(p for p in (self.path, key) if p)
        return f"{self.file}: {dotted or 'top level'}"

    def error(self, key: str | None, message: str) -> ConfigError:
        """A :class:`ConfigError` for ``key`` (raise it)."""
        return ConfigError(f"{self.where(key)}: {message}")

    def __contains__(self, key: str) -> bool:
        return key in self.data

    # -- reads --------------------------------------------------------------------------------
    def _get(self, key: str, default: Any) -> Any:
        self._read.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise self.error(key, "missing (required)")
        return default

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        """The value as parsed, unchecked."""
        return self._get(key, default)

    def str(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> str:
        """A string, optionally one of ``choices``."""
        value = self._get(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {_describe(value)}")
        if choices and value not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def bool(self, key: str, default: Any = _MISSING) -> bool:
        """``true`` or ``false``."""
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_describe(value)}")
        return value

    def int(
        self, key: str, default: Any = _MISSING, *, min: int | None = None, max: int | None = None
    ) -> int:
        """An integer within ``[min, max]``."""
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {_describe(value)}")
        self._check_range(key, value, min, max)
        return value

    def float(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> float:
        """A finite number (integers accepted) within ``[min, max]``, ``> 0`` if ``positive``."""
        value = self._get(key, default)
        return self._number(key, value, min, max, positive)

    def floats(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        length: int | None = None,
        positive: bool = False,
        increasing: bool = False,
    ) -> tuple[float, ...]:
        """A list of finite numbers, of ``length`` if given."""
        value = self._get(key, default)
        if not isinstance(value, list | tuple):
            raise self.error(key, f"expected a list of numbers, got {_describe(value)}")
        if length is not None and len(value) != length:
            raise self.error(key, f"expected {length} numbers, got {len(value)}")
        if not value:
            raise self.error(key, "expected at least one number, got an empty list")
        out = tuple(
            self._number(f"{key}[{i}]", v, None, None, positive) for i, v in enumerate(value)
        )
        if increasing and any(b <= a for a, b in itertools.pairwise(out)):
            raise self.error(key, f"expected increasing values, got {list(out)}")
        return out

    def table(self, key: str, *, required: bool = False) -> Section:
        """A sub-table (empty when absent and not ``required``)."""
        value = self._get(key, _MISSING if required else {})
        if not isinstance(value, Mapping):
            raise self.error(key, f"expected a table, got {_describe(value)}")
        return Section(value, file=self.file, path=".".join(p for p in (self.path, key) if p))

    def finish(self) -> None:
        """Raise for keys that were never read (unknown keys, usually typos)."""
        unknown = sorted(set(self.data) - self._read)
        if unknown:
            names = ", ".join(".".join(p for p in (self.path, k) if p) for k in unknown)
            plural = "s" if len(unknown) > 1 else ""
            raise ConfigError(f"{self.file}: unknown key{plural} {names}")

    # -- helpers ------------------------------------------------------------------------------
    def _number(
        self, key: str, value: Any, lo: float | None, hi: float | None, positive: bool
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {_describe(value)}")
        number = float(value)
        if not math.isfinite(number):
            raise self.error(key, f"expected a finite number, got {value!r}")
        if positive and number <= 0:
            raise self.error(key, f"expected a positive number, got {value!r}")
        self._check_range(key, number, lo, hi)
        return number

    def _check_range(self, key: str, value: float, lo: float | None, hi: float | None) -> None:
        if lo is not None and value < lo:
            raise self.error(key, f"expected at least {lo}, got {value!r}")
        if hi is not None and value > hi:
            raise self.error(key, f"expected at most {hi}, got {value!r}")
