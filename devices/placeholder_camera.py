"""Driver ``sim`` for the camera role until the camera drivers land: settings kept, no capture.

The rig config can name the simulated camera now; its settings are kept as plain data for the
camera session (issue 4, cameras) and ``connect()`` says that capture is not there yet.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .errors import DeviceError
from .protocols import Clock, RawFrame, SoftLimits
from .settings import Section


class PlaceholderCamera:
    """Holds the camera settings; every capture call raises :class:`DeviceError`."""

    def __init__(self, settings: Mapping[str, Any], *, name: str = "camera") -> None:
        self.settings = dict(settings)
        self.name = name

    def _missing(self) -> DeviceError:
        return DeviceError(f"{self.name}: the simulated camera driver is not implemented yet")

    def connect(self) -> None:
        """Raise: there is nothing to connect to yet."""
        raise self._missing()

    def close(self) -> None:
        """Nothing to close."""

    def set_exposure(self, seconds: float) -> float:
        """Raise: no camera yet."""
        raise self._missing()

    def capture_bracket(
        self, exposures_s: Sequence[float], directory: Path, stem: str
    ) -> list[RawFrame]:
        """Raise: no camera yet."""
        raise self._missing()

    def metadata(self) -> Mapping[str, object]:
        """The configured settings."""
        return {"driver": "sim", **self.settings}


def from_settings(
    sec: Section,
    *,
    limits: SoftLimits | None = None,
    clock: Clock | None = None,
    name: str = "camera",
) -> PlaceholderCamera:
    """Keep every key of the role table as plain data (validated by the camera session)."""
    data = {k: sec.raw(k) for k in sec.data}
    sec.finish()
    return PlaceholderCamera(data, name=name)
