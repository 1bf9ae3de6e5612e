"""Measurement sessions on disk: crash-safe, resumable, loadable without running code.

Layout of a session folder (docs/architecture.md, "Data flow")::

    session.json      schema, rig snapshot, nominal bench geometry, calibration, plan,
                      material notes, arm angles, exposures, state
    plan.npz          the plan the scan measures (a copy: the session stands alone)
    journal.jsonl     one JSON line per finished arm angle
    raw/              the raw brackets (aNNNN_i.dng)
    hdr/              merged HDR images (aNNNN.exr, float32)
    samples/          per-angle BRDF samples of every bin the photo sees (aNNNN.npz: bins,
                      RGB values; compact, see pack_samples)
    bins.npz          per-bin trimmed means and counts (rebuildable from samples/)
    reconstructions/  full tables reconstructed from the bins (MERL .binary)

Crash safety: every file is written to a temporary name, fsynced and renamed
(:mod:`core.atomic`); a journal line is appended (and fsynced) only after the files it names
are on disk, so after a kill at any point the journal names complete files only. A torn last
journal line (killed mid-append) is ignored on reading and cut off before the next append.

Calibration: ``session.json``'s ``"calibration"`` is a
:class:`core.acquisition.calibration.files.RigCalibration` dict (geometry, radiometry,
residuals; it has a ``"schema"`` key), and ``"bench"`` stays the rig file's nominal bench;
:attr:`Session.bench` is the calibrated one. Sessions written before the rig calibration hold a
radiometry-only dict (:class:`core.acquisition.radiometry.RadiometricScale`, no ``"schema"``):
they still open, and bin with the nominal bench.

Loading reads JSON and ``np.load(allow_pickle=False)`` only, resolves every path the journal
names inside the folder (no ``..``, no absolute paths) and writes nothing.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import io
import json
import math
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from core import plans as plans_mod
from core.acquisition.bench import Bench, LightArm, PinholeCamera, Sphere
from core.acquisition.binning import BAYER, BinningOptions, Samples, trimmed_mean
from core.acquisition.calibration.files import RigCalibration
from core.acquisition.radiometry import RadiometricScale
from core.atomic import atomic_write, fsync_dir
from core.brdf import TabulatedBrdf
from core.errors import BrdflabError, FormatError
from core.grid import Grid
from core.jsonfile import mapping, numbers, read_json_object
from core.plans import Plan

SCHEMA = 1
KIND = "brdflab-session"
STATES = ("created", "scanning", "paused", "finished")
SUBFOLDERS = ("raw", "hdr", "samples", "reconstructions")


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# ---------------------------------------------------------------------------------------------
# Bench geometry as plain data


def bench_to_dict(bench: Bench) -> dict[str, Any]:
    """JSON-able description of a bench (mm, camera pose world → camera)."""
    cam, sph, arm = bench.camera, bench.sphere, bench.arm
    return {
        "camera": {
            "fx": cam.fx,
            "fy": cam.fy,
            "cx": cam.cx,
            "cy": cam.cy,
            "width": cam.width,
            "height": cam.height,
            "rotation": cam.rotation.tolist(),
            "translation": cam.translation.tolist(),
        },
        "sphere": {"centre": sph.centre.tolist(), "radius": sph.radius},
        "arm": {
            "radius": arm.radius,
            "axis": arm.axis.tolist(),
            "zero": arm.zero.tolist(),
            "pivot": arm.pivot.tolist(),
            # a point light writes nothing: sessions and plans' rig identities stay as before
            **({"diameter": arm.diameter} if arm.diameter > 0 else {}),
        },
    }


def bench_from_dict(data: Mapping[str, Any], *, where: str = "bench") -> Bench:
    """Inverse of :func:`bench_to_dict`; a FormatError names what is wrong."""
    try:
        c, s, a = data["camera"], data["sphere"], data["arm"]
        return Bench(
            PinholeCamera(
                float(c["fx"]),
                float(c["fy"]),
                float(c["cx"]),
                float(c["cy"]),
                int(c["width"]),
                int(c["height"]),
                np.asarray(c["rotation"], dtype=float),
                np.asarray(c["translation"], dtype=float),
            ),
            Sphere(np.asarray(s["centre"], dtype=float), float(s["radius"])),
            LightArm(
                float(a["radius"]),
                np.asarray(a["axis"], dtype=float),
                np.asarray(a["zero"], dtype=float),
                np.asarray(a["pivot"], dtype=float),
                float(a.get("diameter", 0.0)),  # sessions before the light had a size
            ),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise FormatError(f"{where}: bad bench geometry ({type(err).__name__}: {err})") from None


# ---------------------------------------------------------------------------------------------
# The session


class Session:
    """A session folder (see the module notes). Use :meth:`create` or :meth:`open`.

    Attributes
    ----------
    folder : Path
    info : dict
        The contents of ``session.json``.
    """

    def __init__(self, folder: Path, info: dict[str, Any]) -> None:
        self.folder = folder
        self.info = info
        self._plan: Plan | None = None

    # -- creating and opening ---------------------------------------------------------------
    @classmethod
    def create(
        cls,
        folder: str | os.PathLike,
        *,
        bench: Bench,
        plan: Plan,
        angles_deg: Sequence[float],
        exposures_s: Sequence[float],
        calibration: RigCalibration | RadiometricScale | None = None,
        rig: Mapping[str, Any] | None = None,
        material: Mapping[str, Any] | None = None,
        options: BinningOptions | None = None,
    ) -> Session:
        """Make a new session folder (it must not exist or be empty).

        Parameters
        ----------
        folder : path-like
        bench : Bench
            The nominal full-resolution geometry (the raw frames' pixel grid), as the rig
            file gives it; a rig calibration refines it (:attr:`bench`).
        plan : Plan
        angles_deg : sequence of float
            Arm angles in scan order.
        exposures_s : sequence of float
            The bracket.
        calibration : RigCalibration or RadiometricScale, keyword-only
            The rig calibration (or, as older sessions did, the radiometric scale only).
        rig : mapping, keyword-only
            The rig snapshot (:meth:`devices.config.RigConfig.snapshot`).
        material : mapping, keyword-only
            Notes on the sample (name, description, simulated material spec ...).
        options : BinningOptions, keyword-only
        """
        folder = Path(folder)
        if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
            raise BrdflabError(f"{folder}: exists and is not an empty folder; pick a new one")
        folder.mkdir(parents=True, exist_ok=True)
        for sub in SUBFOLDERS:
            (folder / sub).mkdir(exist_ok=True)
        plan.save(folder / "plan.npz")
        opts = options or BinningOptions()
        info = {
            "schema": SCHEMA,
            "kind": KIND,
            "created": _now(),
            "state": "created",
            "rig": dict(rig or {}),
            "bench": bench_to_dict(bench),
            "calibration": None if calibration is None else calibration.to_dict(),
            "plan": {"name": plan.name, "method": plan.method, "file": "plan.npz"},
            "grid": list(plan.grid.shape),
            "material": dict(material or {}),
            "angles_deg": [float(a) for a in angles_deg],
            "exposures_s": [float(t) for t in exposures_s],
            "binning": {
                "min_cos": opts.min_cos,
                "light_radius_mm": opts.light_radius_mm,
                "cfa": opts.cfa,
            },
        }
        session = cls(folder, info)
        session._write_info()
        (folder / "journal.jsonl").touch()
        fsync_dir(folder)
        return session

    @classmethod
    def open(cls, folder: str | os.PathLike) -> Session:
        """Open an existing session (reads only).

        Raises
        ------
        FormatError
            No ``session.json``, broken JSON (a hand edit), another schema version, missing
            keys; the message names the file.
        """
        folder = Path(folder)
        path = folder / "session.json"
        if not folder.exists():
            raise FormatError(f"{folder}: no such session folder")
        if not folder.is_dir():
            raise FormatError(f"{folder}: a file, not a session folder")
        if not path.is_file():
            raise FormatError(f"{folder}: not a brdflab session (no session.json)")
        info = read_json_object(path, what="a brdflab session file")
        if info.get("kind") != KIND:
            raise FormatError(f"{path}: not a brdflab session file")
        if info.get("schema") != SCHEMA:
            raise FormatError(
                f"{path}: session schema {info.get('schema')!r}; this brdflab reads {SCHEMA}"
            )
        missing = [
            k
            for k in ("bench", "plan", "grid", "angles_deg", "exposures_s", "state")
            if k not in info
        ]
        if missing:
            raise FormatError(f"{path}: missing {', '.join(missing)}")
        if info["state"] not in STATES:
            raise FormatError(f"{path}: unknown state {info['state']!r}")
        _check_fields(info, where=str(path))
        session = cls(folder, info)
        # Validate everything a scan, a re-binning or an export will read now, not midway:
        # the geometry, the calibration, the grid and the plan copy (on that grid).
        session.bench  # noqa: B018
        session.calibration  # noqa: B018
        session.grid  # noqa: B018
        session.plan  # noqa: B018
        return session

    # -- what it holds ----------------------------------------------------------------------
    @property
    def nominal_bench(self) -> Bench:
        """The full-resolution bench as the rig file describes it (before calibration)."""
        return bench_from_dict(self.info["bench"], where=str(self.folder / "session.json"))

    @property
    def bench(self) -> Bench:
        """The full-resolution bench the scan bins with: calibrated when the session has a
        rig calibration (:meth:`RigCalibration.bench`), else the nominal one."""
        nominal = self.nominal_bench
        rig_cal = self.rig_calibration
        return nominal if rig_cal is None else rig_cal.bench(nominal)

    @property
    def grid(self) -> Grid:
        try:
            return Grid(*(int(v) for v in self.info["grid"]))
        except (TypeError, ValueError) as err:
            raise FormatError(f"{self.folder / 'session.json'}: bad grid ({err})") from None

    @property
    def plan(self) -> Plan:
        """The plan, from the session's own copy."""
        if self._plan is None:
            plan = plans_mod.load(self._inside(self.info["plan"].get("file", "plan.npz")))
            if plan.grid != self.grid:
                raise FormatError(
                    f"{self.folder}: plan is on a {plan.grid} grid, the session on {self.grid}"
                )
            self._plan = plan
        return self._plan

    @property
    def rig_calibration(self) -> RigCalibration | None:
        """The rig calibration, or None (none yet, or an older radiometry-only session)."""
        cal = self.info.get("calibration")
        if cal is None or not _is_rig_calibration(cal):
            return None
        return RigCalibration.from_dict(cal, where=f"{self.folder / 'session.json'}: calibration")

    @property
    def calibration(self) -> RadiometricScale | None:
        """The radiometric scale the scan bins with (what :func:`core.acquisition.scan.scan`
        takes)."""
        cal = self.info.get("calibration")
        if cal is None:
            return None
        where = f"{self.folder / 'session.json'}: calibration"
        if not isinstance(cal, Mapping):
            raise FormatError(f"{where}: expected a JSON object, got {type(cal).__name__}")
        if _is_rig_calibration(cal):
            return RigCalibration.from_dict(cal, where=where).radiometry
        return RadiometricScale.from_dict(cal, where=where)

    @property
    def options(self) -> BinningOptions:
        b = self.info.get("binning", {})
        return BinningOptions(
            min_cos=float(b.get("min_cos", BinningOptions.min_cos)),
            light_radius_mm=float(b.get("light_radius_mm", BinningOptions.light_radius_mm)),
            cfa=b.get("cfa"),  # None in sessions from before it was recorded
        )

    @property
    def angles_deg(self) -> list[float]:
        return [float(a) for a in self.info["angles_deg"]]

    @property
    def exposures_s(self) -> list[float]:
        return [float(t) for t in self.info["exposures_s"]]

    @property
    def state(self) -> str:
        return str(self.info["state"])

    def folder_of(self, kind: str) -> Path:
        """``raw``, ``hdr``, ``samples`` or ``reconstructions`` (created if missing)."""
        if kind not in SUBFOLDERS:
            raise ValueError(f"no session folder {kind!r}")
        path = self.folder / kind
        path.mkdir(exist_ok=True)
        return path

    def _inside(self, rel: str) -> Path:
        """A path the session names, checked to lie inside the folder."""
        if not isinstance(rel, str) or not rel or os.path.isabs(rel) or ".." in Path(rel).parts:
            raise FormatError(f"{self.folder}: refuses the path {rel!r} (outside the session)")
        path = (self.folder / rel).resolve()
        root = self.folder.resolve()
        if root not in path.parents:
            raise FormatError(f"{self.folder}: refuses the path {rel!r} (outside the session)")
        return path

    # -- writing ------------------------------------------------------------------------------
    def _write_info(self) -> None:
        text = json.dumps(self.info, indent=2, allow_nan=False) + "\n"
        atomic_write(self.folder / "session.json", text.encode("utf-8"))

    def update(self, **fields: Any) -> None:
        """Change top-level fields of ``session.json`` (atomically)."""
        if "state" in fields and fields["state"] not in STATES:
            raise ValueError(f"unknown state {fields['state']!r}")
        self.info.update(fields)
        self._write_info()

    def set_calibration(self, calibration: RigCalibration | RadiometricScale) -> None:
        """Store the rig calibration; a radiometric scale alone replaces the radiometry of
        the session's rig calibration when it has one (else it is stored as older sessions
        stored it)."""
        if isinstance(calibration, RadiometricScale):
            rig_cal = self.rig_calibration
            if rig_cal is not None:
                calibration = dataclasses.replace(rig_cal, radiometry=calibration)
        self.update(calibration=calibration.to_dict())

    def write_samples(self, index: int, samples: Samples, *, angle_deg: float) -> str:
        """Store one arm angle's samples as ``samples/aNNNN.npz``; returns the relative path.

        Compact (:func:`pack_samples`): sorted by bin, bins int32, values float16 times a
        power-of-two ``values_scale`` (relative rounding ≤ 2⁻¹¹), compressed.
        """
        rel = f"samples/a{index:04d}.npz"
        data = _npz_fast({**pack_samples(samples), "angle_deg": np.float64(angle_deg)})
        self.folder_of("samples")
        atomic_write(self.folder / rel, data)
        return rel

    def append_journal(self, entry: Mapping[str, Any]) -> None:
        """Append one finished arm angle; call only once the files it names are on disk."""
        for rel in _named_files(entry):
            if not self._inside(rel).is_file():
                raise BrdflabError(f"{self.folder}: journal entry names {rel}, which is missing")
        path = self.folder / "journal.jsonl"
        line = json.dumps(dict(entry), allow_nan=False) + "\n"
        with open(path, "a+b") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() > 0:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":  # a torn line from a kill mid-append: cut it off
                    f.seek(0)
                    data = f.read()
                    f.truncate(data.rfind(b"\n") + 1)
                    f.seek(0, os.SEEK_END)
            f.write(line.encode("utf-8"))
            f.flush()
            os.fsync(f.fileno())

    # -- reading ------------------------------------------------------------------------------
    def journal(self) -> list[dict[str, Any]]:
        """Finished arm angles, in the order they finished.

        Raises
        ------
        FormatError
            A line in the middle is not JSON, or an entry names a file that is missing.
        """
        path = self.folder / "journal.jsonl"
        if not path.is_file():
            return []
        data = path.read_bytes()
        lines = data.split(b"\n")
        torn = lines[-1]  # empty when the file ends with a newline
        entries = []
        n_angles = len(self.info["angles_deg"])
        for n, raw in enumerate(lines[:-1], start=1):
            if not raw.strip():
                continue
            try:
                entry = json.loads(raw)
            except (json.JSONDecodeError, UnicodeDecodeError):
                raise FormatError(f"{path}: line {n} is not a journal entry") from None
            index = _check_entry(entry, n_angles=n_angles, where=f"{path}: line {n}")
            for rel in _named_files(entry):
                if not self._inside(rel).is_file():
                    raise FormatError(f"{path}: line {n} names {rel}, which is missing")
            entry["index"] = index
            entries.append(entry)
        del torn  # an unfinished last line is an angle that did not finish
        return entries

    def finished(self) -> dict[int, dict[str, Any]]:
        """Journal entries by arm-angle index (a redone angle: the last entry wins)."""
        return {e["index"]: e for e in self.journal()}

    def read_samples(self, entry: Mapping[str, Any]) -> Samples:
        """The samples a journal entry names (either layout, see :func:`unpack_samples`)."""
        path = self._inside(entry["samples"])
        try:
            # Our own handle: np.load leaks the one it opens when the zip is broken.
            with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:
                arrays = {k: z[k] for k in ("bins", "values", "values_scale") if k in z.files}
            samples = unpack_samples(arrays)
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as err:
            raise FormatError(f"{path}: not a samples file ({err})") from None
        bins = samples.bins
        if bins.size and (bins.min() < 0 or bins.max() >= self.grid.size):
            raise FormatError(f"{path}: bin index outside the {self.grid} grid")
        return samples

    def all_samples(self) -> Samples:
        """Every finished angle's samples, concatenated."""
        parts = [self.read_samples(e) for e in self.finished().values()]
        if not parts:
            return Samples(np.empty(0, np.int64), np.empty((0, 3), np.float32))
        return Samples(
            np.concatenate([p.bins for p in parts]), np.concatenate([p.values for p in parts])
        )

    def rebuild_bins(self) -> Path:
        """Write ``bins.npz``: measured bins, trimmed means (n, 3) and counts (n, 3)."""
        s = self.all_samples()
        mean, count = trimmed_mean(s.bins, s.values, n_bins=self.grid.size)
        measured = np.flatnonzero(np.any(count > 0, axis=0))
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            bins=measured.astype(np.int64),
            mean=mean[:, measured].T.copy(),
            count=count[:, measured].T.astype(np.int32),
            grid=np.asarray(self.grid.shape, dtype=np.int64),
        )
        return atomic_write(self.folder / "bins.npz", buf.getvalue())

    def reconstruction_path(self, name: str) -> Path:
        """Where a reconstruction called ``name`` goes (``reconstructions/NAME.binary``)."""
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
        return self.folder_of("reconstructions") / f"{safe}.binary"


#: Largest magnitude a packed value takes (float16's largest finite is 65504): the power-of-two
#: scale puts the file's largest value in [2¹³, 2¹⁴), far above float16's smallest normal.
_F16_TOP = 2.0**14


def pack_samples(samples: Samples) -> dict[str, np.ndarray]:
    """One image's samples as a samples file stores them (arrays for ``np.savez_compressed``).

    ``bins`` int32 sorted (stable: a bin's samples keep their order), ``values`` float16 of
    the values divided by ``values_scale``, a power of two that puts the largest magnitude in
    [2¹³, 2¹⁴): relative rounding ≤ 2⁻¹¹ (4.9e-4) per value, rms 2e-4, some 60 times below the
    spread of a bin's samples on the simulated lab camera (benchmarks/bench_photo.py,
    docs/benchmarks.md); NaN stays NaN. Sorted bins compress to about 1 byte a sample: some
    4 bytes a sample in all, against 11 for int64 bins and float32 values.
    """
    bins = np.asarray(samples.bins)
    values = np.asarray(samples.values, dtype=np.float32)
    if bins.ndim != 1 or values.shape != (bins.size, 3):
        raise ValueError(f"samples have shapes {bins.shape} and {values.shape}")
    order = np.argsort(bins, kind="stable")
    bins, values = bins[order], values[order]
    finite = np.abs(values[np.isfinite(values)])
    top = float(finite.max()) if finite.size else 0.0
    exponent = math.floor(math.log2(top)) + 1 - 14 if top > 0 else 0
    exponent = min(max(exponent, -120), 120)  # 1/scale stays a finite float32
    scale = math.ldexp(1.0, exponent)
    packed = (values * np.float32(1.0 / scale)).astype(np.float16)  # exact: a power of two
    itype = np.int32 if bins.size == 0 or int(bins.max()) < 2**31 else np.int64
    return {"bins": bins.astype(itype), "values": packed, "values_scale": np.float64(scale)}


def _npz_fast(arrays: Mapping[str, np.ndarray]) -> bytes:
    """An ``.npz`` as ``np.savez_compressed`` writes it, at deflate level 1: 2× faster, ~2 % larger
    on a photo's samples (docs/benchmarks.md); ``np.load`` reads it the same."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for key, value in arrays.items():
            with zf.open(f"{key}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    return buf.getvalue()


def unpack_samples(arrays: Mapping[str, np.ndarray]) -> Samples:
    """:class:`Samples` from a samples file's arrays: :func:`pack_samples`' layout, or the
    older one (int64 bins, float32 values, no ``values_scale``).

    Raises
    ------
    ValueError
        Shapes or types that are not samples.
    """
    bins, values = arrays["bins"], arrays["values"]
    if bins.ndim != 1 or values.shape != (bins.size, 3):
        raise ValueError(f"samples have shapes {bins.shape} and {values.shape}")
    if bins.dtype.kind not in "iu" or values.dtype.kind != "f":
        raise ValueError(f"samples have types {bins.dtype} and {values.dtype}")
    out = values.astype(np.float32)
    if "values_scale" in arrays:
        scale = float(arrays["values_scale"])
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"values_scale {scale!r} is not a positive number")
        out *= np.float32(scale)
    return Samples(bins.astype(np.int64), out)


def _is_rig_calibration(data: Any) -> bool:
    # A RigCalibration dict carries its schema; the older radiometry-only dict does not.
    return isinstance(data, Mapping) and "schema" in data


def _check_fields(info: Mapping[str, Any], *, where: str) -> None:
    """Types of the ``session.json`` fields a hand edit can break (FormatError names the key)."""
    mapping(info["plan"], where=f"{where}: plan")
    for key in ("rig", "material", "binning"):
        if info.get(key) is not None:
            mapping(info[key], where=f"{where}: {key}")
    numbers(info["angles_deg"], where=f"{where}: angles_deg")
    numbers(info["exposures_s"], where=f"{where}: exposures_s", positive=True, empty=False)
    binning = info.get("binning") or {}
    for key in ("min_cos", "light_radius_mm"):
        if key in binning:
            numbers([binning[key]], where=f"{where}: binning.{key}")
    if binning.get("cfa") is not None and binning["cfa"] not in BAYER:
        raise FormatError(
            f"{where}: binning.cfa: expected one of {', '.join(BAYER)} or null, "
            f"got {binning['cfa']!r}"
        )


def _check_entry(entry: Any, *, n_angles: int, where: str) -> int:
    """A journal entry's arm-angle index (in range) after checking the fields binning reads."""
    if not isinstance(entry, dict):
        raise FormatError(f"{where}: not a journal entry")
    index = entry.get("index")
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n_angles:
        raise FormatError(
            f"{where}: arm-angle index {index!r} is not one of the session's 0..{n_angles - 1}"
        )
    if "actual_deg" in entry:
        numbers([entry["actual_deg"]], where=f"{where}: actual_deg")
    for key in ("hdr", "samples"):
        if key in entry and entry[key] is not None and not isinstance(entry[key], str):
            raise FormatError(f"{where}: {key} must be a file name")
    if not isinstance(entry.get("raw", []), list):
        raise FormatError(f"{where}: raw must be a list of file names")
    return index


def _named_files(entry: Mapping[str, Any]) -> list[str]:
    files = list(entry.get("raw", []))
    for key in ("hdr", "samples"):
        if entry.get(key):
            files.append(entry[key])
    return files


def measured_table(session: Session, *, name: str | None = None) -> TabulatedBrdf:
    """The session's measurement as a table: per-bin trimmed means, NaN elsewhere.

    Only physically valid bins carry values. This is what
    :func:`core.reconstruction.reconstruct.reconstruct`
    takes as ``measured``.
    """
    s = session.all_samples()
    grid = session.grid
    mean, _ = trimmed_mean(s.bins, s.values, n_bins=grid.size)
    values = mean.reshape(3, *grid.shape)
    values = np.where(grid.valid, values, np.nan)
    label = name or str(session.info.get("material", {}).get("name") or session.folder.name)
    return TabulatedBrdf(values, name=label, meta={"session": str(session.folder)})
