"""Driver ``tethered``: a camera whose vendor software drops raw files into a folder.

Tethering programs (EOS Utility, Nikon Camera Control, Sony Imaging Edge, Capture One,
digiCamControl, ...) save each shot into a watched folder. This driver asks for a bracket
— it writes a request file a lab script or the operator can act on, and names the
exposures in it — then waits for as many new raw files as there are exposures, in order
of modification time (then name), each once its size has stopped changing (the vendor
program may still be writing it). Each file is copied (or moved) into the session's folder
as ``{stem}_{i}{ext}``, and the exposure the camera actually used is read from the raw's
metadata with rawpy, falling back to the requested time where LibRaw cannot tell.

Polling goes through a :class:`~devices.protocols.Clock`, so tests drive it with a fake one.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from core.atomic import atomic_write

from ..clock import RealClock
from ..errors import DeviceError, DeviceTimeoutError
from ..protocols import Clock, RawFrame, SoftLimits
from ..settings import Section
from .exposure import checked_exposure
from .raw_metadata import RAW_EXTENSIONS, frame_from_raw

#: The request file written into the watched folder before each bracket.
REQUEST_NAME = "brdflab-request.json"

_Snapshot = dict[str, tuple[int, int]]  # name -> (mtime_ns, size)


class TetheredCamera:
    """Raws dropped into ``watch_dir`` by the camera maker's tethering software.

    Parameters
    ----------
    watch_dir : path-like
        The folder the tethering software saves into.
    extensions : sequence of str, keyword-only
        Raw file extensions to accept (case-insensitive, with the dot).
    timeout_s : float, keyword-only
        A whole bracket must arrive within this many seconds of the request.
    poll_s : float, keyword-only
        How often the folder is listed.
    request_file : bool, keyword-only
        Write :data:`REQUEST_NAME` into ``watch_dir`` before each bracket.
    keep_originals : bool, keyword-only
        Copy the files into the session (True) or move them (False).
    clock : Clock, keyword-only
    name : str, keyword-only
    """

    def __init__(
        self,
        watch_dir: str | os.PathLike,
        *,
        extensions: Sequence[str] = RAW_EXTENSIONS,
        timeout_s: float = 60.0,
        poll_s: float = 0.2,
        request_file: bool = True,
        keep_originals: bool = True,
        clock: Clock | None = None,
        name: str = "camera",
    ) -> None:
        self.watch_dir = Path(watch_dir).expanduser()
        self.extensions = tuple(
            e.lower() if e.startswith(".") else f".{e.lower()}" for e in extensions
        )
        self.timeout_s = float(timeout_s)
        self.poll_s = float(poll_s)
        self.request_file = request_file
        self.keep_originals = keep_originals
        self.clock: Clock = clock or RealClock()
        self.name = name
        self._exposure_s = 0.0
        self._connected = False
        self._requests = 0

    def connect(self) -> None:
        """Check that the watched folder exists (idempotent)."""
        if not self.watch_dir.is_dir():
            raise DeviceError(
                f"{self.name}: tethering folder {self.watch_dir} does not exist; point the "
                "camera software's save folder and camera.watch_dir at the same folder"
            )
        self._connected = True

    def close(self) -> None:
        """Nothing to release."""
        self._connected = False

    def set_exposure(self, seconds: float) -> float:
        """Record the exposure to request; the camera software sets it, so it is returned as is."""
        value = checked_exposure(self.name, seconds)
        self._exposure_s = value
        return value

    def capture_bracket(
        self, exposures_s: Sequence[float], directory: Path, stem: str
    ) -> list[RawFrame]:
        """Request a bracket and collect the raw files that arrive for it.

        Raises
        ------
        DeviceTimeoutError
            Fewer files than exposures arrived within ``timeout_s``.
        DeviceError
            Not connected, or the files cannot be copied.
        """
        if not self._connected:
            raise DeviceError(f"{self.name}: not connected; call connect() first")
        exposures = [self.set_exposure(t) for t in exposures_s]
        directory = Path(directory)
        if not directory.is_dir():
            raise DeviceError(f"{self.name}: raw folder {directory} does not exist")
        before = self._snapshot()
        self._request(exposures, stem)
        arrived = self._wait_for(len(exposures), before)
        frames = []
        for i, (source, requested) in enumerate(zip(arrived, exposures, strict=True)):
            target = directory / f"{stem}_{i}{source.suffix.lower()}"
            self._transfer(source, target)
            frames.append(_frame(target, requested, source))
        return frames

    def metadata(self) -> Mapping[str, object]:
        """The folder and filters (the camera itself is known only through its files)."""
        return {
            "driver": "tethered",
            "watch_dir": str(self.watch_dir),
            "extensions": list(self.extensions),
        }

    # -- internals ------------------------------------------------------------------------
    def _snapshot(self) -> _Snapshot:
        found: _Snapshot = {}
        try:
            entries = list(os.scandir(self.watch_dir))
        except OSError as err:
            raise DeviceError(f"{self.name}: cannot list {self.watch_dir}: {err}") from err
        for entry in entries:
            if entry.name.startswith(".") or Path(entry.name).suffix.lower() not in self.extensions:
                continue  # hidden names are partial downloads of some tethering programs
            try:
                st = entry.stat()
            except OSError:  # vanished between listing and stat: not ours to report
                continue
            if entry.is_file():
                found[entry.name] = (st.st_mtime_ns, st.st_size)
        return found

    def _request(self, exposures: list[float], stem: str) -> None:
        self._requests += 1
        if not self.request_file:
            return
        body = {"request": self._requests, "stem": stem, "exposures_s": exposures}
        try:
            atomic_write(self.watch_dir / REQUEST_NAME, json.dumps(body).encode() + b"\n")
        except Exception as err:
            raise DeviceError(f"{self.name}: cannot write the bracket request: {err}") from err

    def _wait_for(self, count: int, before: _Snapshot) -> list[Path]:
        start = self.clock.monotonic()
        seen: _Snapshot = {}
        while True:
            now = self._snapshot()
            fresh = {n: s for n, s in now.items() if before.get(n) != s}
            # A file counts once two listings agree on its size and time: written out.
            ready = {n: s for n, s in fresh.items() if seen.get(n) == s and s[1] > 0}
            if len(ready) >= count:
                names = sorted(ready, key=lambda n: (ready[n][0], n))[:count]
                return [self.watch_dir / n for n in names]
            seen = fresh
            if self.clock.monotonic() - start >= self.timeout_s:
                exts = "/".join(e.lstrip(".") for e in self.extensions)
                raise DeviceTimeoutError(
                    f"{self.name}: {len(ready)} of {count} raw files ({exts}) arrived in "
                    f"{self.watch_dir} within {self.timeout_s:g} s; is the tethering software "
                    "saving there, and did the camera fire?"
                )
            self.clock.sleep(self.poll_s)

    def _transfer(self, source: Path, target: Path) -> None:
        try:
            if self.keep_originals:
                shutil.copy2(source, target)
            else:
                shutil.move(source, target)
        except OSError as err:
            raise DeviceError(f"{self.name}: cannot copy {source.name} to {target}: {err}") from err


def _frame(path: Path, requested: float, source: Path) -> RawFrame:
    meta: dict[str, object] = {"source": str(source), "requested_exposure_s": requested}
    return frame_from_raw(path, requested, meta)


def from_settings(
    sec: Section,
    *,
    limits: SoftLimits | None = None,
    clock: Clock | None = None,
    name: str = "camera",
    geometry: Any = None,
) -> TetheredCamera:
    """Keys: ``watch_dir`` (required), ``extensions``, ``timeout_s``, ``poll_s``,
    ``request_file``, ``keep_originals`` (see ``docs/devices.md``)."""
    watch = sec.str("watch_dir")
    exts = sec.raw("extensions", list(RAW_EXTENSIONS))
    if not isinstance(exts, list) or not exts or not all(isinstance(e, str) and e for e in exts):
        raise sec.error("extensions", f"expected a list of file extensions, got {exts!r}")
    camera = TetheredCamera(
        watch,
        extensions=exts,
        timeout_s=sec.float("timeout_s", 60.0, positive=True),
        poll_s=sec.float("poll_s", 0.2, positive=True),
        request_file=sec.bool("request_file", True),
        keep_originals=sec.bool("keep_originals", True),
        clock=clock,
        name=name,
    )
    sec.finish()
    return camera
