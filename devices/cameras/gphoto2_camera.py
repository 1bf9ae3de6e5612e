"""Driver ``gphoto2``: a USB-tethered camera through libgphoto2 (optional extra).

python-gphoto2 is imported only on :meth:`Gphoto2Camera.connect`, so brdflab installs and
runs without it; a rig that names this driver without it says to install
``brdflab[gphoto2]``. A bracket sets the ``shutterspeed`` widget to the nearest choice the
camera offers (``get_single_config``/``set_single_config``), fires
(``capture(GP_CAPTURE_IMAGE)``), and downloads the file (``file_get(...).save(path)``).
The exposure is then read back from the raw with rawpy where LibRaw can, else taken from
the shutter-speed choice. The camera must be in manual exposure mode and save raw files.
"""

from __future__ import annotations

import contextlib
import importlib
import math
from collections.abc import Mapping, Sequence
from fractions import Fraction
from pathlib import Path
from types import ModuleType
from typing import Any

from ..errors import DeviceConnectionError, DeviceError
from ..protocols import Clock, RawFrame, SoftLimits
from ..settings import Section
from .exposure import checked_exposure
from .raw_metadata import frame_from_raw

#: libgphoto2's "no camera found" (GP_ERROR_MODEL_NOT_FOUND).
NO_CAMERA = -105


def import_gphoto2() -> ModuleType:
    """The ``gphoto2`` module, or a :class:`DeviceError` saying how to install it."""
    try:
        return importlib.import_module("gphoto2")
    except ImportError as err:
        raise DeviceError(
            "the gphoto2 camera driver needs python-gphoto2: pip install 'brdflab[gphoto2]'"
        ) from err


def parse_shutter(text: str) -> float | None:
    """Seconds of a gphoto2 shutter-speed choice (``"1/250"``, ``"0.3"``, ``"30"``,
    ``"2s"``, ``'1"'``); ``None`` for ``"bulb"``, ``"auto"`` and the like."""
    value = text.strip().lower().rstrip('s"').strip()
    try:
        seconds = float(Fraction(value))
    except (ValueError, ZeroDivisionError):
        return None
    return seconds if seconds > 0 and math.isfinite(seconds) else None


class Gphoto2Camera:
    """A camera driven over USB (PTP) by libgphoto2.

    Parameters
    ----------
    gphoto2 : module, keyword-only
        The ``gphoto2`` module (injected by tests; imported on connect when None).
    delete_after_download : bool, keyword-only
        Delete each frame from the camera's card once saved.
    name : str, keyword-only
    """

    def __init__(
        self,
        *,
        gphoto2: ModuleType | Any = None,
        delete_after_download: bool = True,
        name: str = "camera",
    ) -> None:
        self.name = name
        self.delete_after_download = delete_after_download
        self._gp = gphoto2
        self._camera: Any = None
        self._choices: dict[str, float] = {}
        self._exposure_s: float | None = None

    # -- Camera protocol ------------------------------------------------------------------
    def connect(self) -> None:
        """Find the camera and read its shutter speeds (idempotent)."""
        if self._camera is not None:
            return
        gp = self._gp = self._gp or import_gphoto2()
        camera = gp.Camera()
        try:
            camera.init()
        except gp.GPhoto2Error as err:
            if getattr(err, "code", None) == NO_CAMERA:
                raise DeviceConnectionError(
                    f"{self.name}: gphoto2 found no camera; is it on, connected by USB, and "
                    "not held by another program (a desktop photo importer)?"
                ) from err
            raise DeviceConnectionError(
                f"{self.name}: gphoto2 could not open the camera: {err}"
            ) from err
        self._camera = camera
        try:
            self._choices = self._shutter_choices()
        except DeviceError:
            self.close()
            raise

    def close(self) -> None:
        """Release the camera (idempotent)."""
        camera, self._camera = self._camera, None
        if camera is not None:
            # Closing must not fail: the USB link may already be gone.
            with contextlib.suppress(Exception):
                camera.exit()

    def set_exposure(self, seconds: float) -> float:
        """Set ``shutterspeed`` to the nearest choice (in stops); returns its time."""
        camera = self._require()
        value = checked_exposure(self.name, seconds)
        label = min(self._choices, key=lambda c: abs(math.log(self._choices[c] / value)))
        gp = self._gp
        try:
            widget = camera.get_single_config("shutterspeed")
            widget.set_value(label)
            camera.set_single_config("shutterspeed", widget)
        except gp.GPhoto2Error as err:
            raise DeviceError(f"{self.name}: cannot set shutter speed {label}: {err}") from err
        self._exposure_s = self._choices[label]
        return self._exposure_s

    def capture_bracket(
        self, exposures_s: Sequence[float], directory: Path, stem: str
    ) -> list[RawFrame]:
        """Set each exposure, fire, download to ``directory/{stem}_{i}{ext}``."""
        directory = Path(directory)
        if not directory.is_dir():
            raise DeviceError(f"{self.name}: raw folder {directory} does not exist")
        frames = []
        for i, seconds in enumerate(exposures_s):
            used = self.set_exposure(seconds)
            frames.append(self._capture_one(directory, f"{stem}_{i}", used, seconds))
        return frames

    def metadata(self) -> Mapping[str, object]:
        """Driver, model (when the camera reports it) and the shutter speeds offered."""
        meta: dict[str, object] = {"driver": "gphoto2"}
        if self._camera is not None:
            with contextlib.suppress(Exception):  # optional; some bodies do not report it
                meta["model"] = str(self._camera.get_abilities().model)
            meta["shutter_speeds_s"] = sorted(self._choices.values())
        return meta

    # -- internals ------------------------------------------------------------------------
    def _require(self) -> Any:
        if self._camera is None:
            raise DeviceError(f"{self.name}: not connected; call connect() first")
        return self._camera

    def _shutter_choices(self) -> dict[str, float]:
        gp = self._gp
        try:
            widget = self._camera.get_single_config("shutterspeed")
            labels = [widget.get_choice(i) for i in range(widget.count_choices())]
        except gp.GPhoto2Error as err:
            raise DeviceError(
                f"{self.name}: the camera has no shutterspeed setting ({err}); put it in "
                "manual (M) exposure mode"
            ) from err
        choices = {label: s for label in labels if (s := parse_shutter(label)) is not None}
        if not choices:
            raise DeviceError(
                f"{self.name}: the camera offers no timed shutter speeds ({labels}); put it "
                "in manual (M) exposure mode"
            )
        return choices

    def _capture_one(self, directory: Path, stem: str, used: float, requested: float) -> RawFrame:
        camera, gp = self._require(), self._gp
        try:
            where = camera.capture(gp.GP_CAPTURE_IMAGE)
            target = directory / f"{stem}{Path(where.name).suffix.lower()}"
            camera.file_get(where.folder, where.name, gp.GP_FILE_TYPE_NORMAL).save(str(target))
            if self.delete_after_download:
                camera.file_delete(where.folder, where.name)
        except gp.GPhoto2Error as err:
            raise DeviceError(f"{self.name}: capture failed: {err}") from err
        meta: dict[str, object] = {
            "camera_file": f"{where.folder.rstrip('/')}/{where.name}",
            "requested_exposure_s": requested,
            "shutter_setting_s": used,
        }
        return frame_from_raw(target, used, meta)


def from_settings(
    sec: Section,
    *,
    limits: SoftLimits | None = None,
    clock: Clock | None = None,
    name: str = "camera",
    geometry: Any = None,
) -> Gphoto2Camera:
    """Keys: ``delete_after_download`` (default true). python-gphoto2 is needed on connect."""
    camera = Gphoto2Camera(delete_after_download=sec.bool("delete_after_download", True), name=name)
    sec.finish()
    return camera
