"""A corpus: many BRDFs tabulated on one grid, the database CWB analysis and fitting learn from.

A corpus folder holds two files:

- ``corpus.json``: format name and schema version, material names (in row order), grid shape,
  source description, excluded names, dtype, tabulation convention, creation time, the
  SHA-256 of the values (the corpus identity plans refer to);
- ``values.f32``: raw little-endian float32, C order, shape
  (n_materials, 3, n_th, n_td, n_pd), BRDF in 1/sr at the grid's lower-edge positions
  (``core.grid``). Bins outside ``grid.valid`` are stored as 0, as are valid bins a source
  left unmeasured (their counts are in ``corpus.json`` under ``"zero_filled"``).

:func:`build` writes both crash-safe: the values go to a temporary file in the folder, one
material at a time through a memory map of that material alone (peak memory ≈ one material),
are fsynced and renamed, and ``corpus.json`` is renamed into place last, so a folder without
``corpus.json`` is never mistaken for a corpus. :func:`load` maps the values read-only.

Sources (``build``'s ``source``, the CLI's ``--source``):

- ``"synthetic"`` or ``"synthetic:N"``: N (default 100) analytic materials from
  ``core.materials.models.library.synthetic_materials(N, seed=0)``, the embedded default;
- ``"merl:DIR"``: every ``*.binary`` file in DIR (a grid other than the files' own is
  resampled trilinearly at the target's lower-edge positions);
- ``"nbrdf:ZIP"``: the Neural-BRDF networks of a zip (or one ``.h5``), see ``core.materials.nbrdf``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import difflib
import hashlib
import json
import os
import secrets
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from core import merl
from core.atomic import fsync_dir, fsync_file
from core.brdf import TabulatedBrdf
from core.errors import ConfigError, FormatError
from core.grid import MERL_GRID, TABULATION, Grid
from core.materials import nbrdf
from core.tabulate import tabulate

FORMAT = "brdflab-corpus"
SCHEMA = 1
JSON_NAME = "corpus.json"
VALUES_NAME = "values.f32"
DTYPE = np.dtype("<f4")
#: Number of synthetic materials of the embedded default corpus.
N_SYNTHETIC = 100
#: The paper's four test materials ("orange plastic" is specular-orange-phenolic).
PAPER_TEST_MATERIALS = ("dark-red-paint", "gold-paint", "alum-bronze", "specular-orange-phenolic")
#: Where the shared Neural-BRDF zip lies relative to this checkout.
SHARED_NBRDF_ZIP = Path(__file__).resolve().parents[3] / "shared" / "data" / "merl_nbrdf.zip"

#: Called as ``(done, total, material)`` after each material tabulated.
MaterialProgress = Callable[[int, int, str], None]
_Fill = Callable[[np.ndarray], None]


# -- sources ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Source:
    """Where a corpus's materials come from.

    Parameters
    ----------
    kind : {"synthetic", "merl", "nbrdf"}
    path : Path or None
        The folder of ``.binary`` files or the Neural-BRDF zip; None for synthetic.
    count : int
        Number of synthetic materials (ignored otherwise).
    """

    kind: str
    path: Path | None = None
    count: int = N_SYNTHETIC

    def __str__(self) -> str:
        if self.kind == "synthetic":
            return "synthetic" if self.count == N_SYNTHETIC else f"synthetic:{self.count}"
        return f"{self.kind}:{self.path}"


def parse_source(spec: str | Source) -> Source:
    """Parse ``"synthetic[:N]"``, ``"merl:DIR"`` or ``"nbrdf:ZIP"``.

    Raises
    ------
    ConfigError
        Unknown kind, missing path, bad count.
    """
    if isinstance(spec, Source):
        return spec
    kind, _, rest = str(spec).partition(":")
    kind = kind.strip().lower()
    if kind == "synthetic":
        if not rest:
            return Source("synthetic")
        try:
            count = int(rest)
        except ValueError:
            count = 0
        if count < 1:
            raise ConfigError(f"source {spec!r}: synthetic:N needs a positive count N")
        return Source("synthetic", count=count)
    if kind in ("merl", "nbrdf"):
        if not rest:
            raise ConfigError(f"source {spec!r}: {kind}: needs a path, e.g. {kind}:PATH")
        return Source(kind, Path(rest).expanduser())
    raise ConfigError(f"source {spec!r}: expected synthetic, merl:DIR or nbrdf:ZIP")


def default_source() -> str:
    """``"nbrdf:<zip>"`` when the shared Neural-BRDF zip lies beside the checkout, else
    ``"synthetic"`` (the embedded default)."""
    return f"nbrdf:{SHARED_NBRDF_ZIP}" if SHARED_NBRDF_ZIP.is_file() else "synthetic"


@dataclass
class _Plan:
    """A source opened for building: names in row order and how to tabulate each."""

    names: list[str]
    origins: dict[str, str]
    tables: Callable[[Sequence[str]], Iterator[tuple[str, _Fill]]]


def _open_source(source: Source, grid: Grid) -> _Plan:
    if source.kind == "synthetic":
        from core.materials.models.library import synthetic_materials

        materials = {m.name: m for m in synthetic_materials(source.count, seed=0)}
        if len(materials) != source.count:
            raise ConfigError(f"source {source}: material names are not unique")

        def synthetic_tables(names: Sequence[str]) -> Iterator[tuple[str, _Fill]]:
            for name in names:
                m = materials[name]

                def fill(out: np.ndarray, m=m) -> None:
                    out[...] = tabulate(m.eval, grid, invalid=0.0, name=m.name).values

                yield name, fill

        origins = {n: f"{m.model or type(m).__name__} {m.params()}" for n, m in materials.items()}
        return _Plan(list(materials), origins, synthetic_tables)

    if source.kind == "merl":
        folder = source.path
        if not folder.is_dir():
            raise ConfigError(f"source {source}: {folder} is not a folder")
        files = {p.stem: p for p in sorted(folder.glob("*.binary")) if p.is_file()}
        if not files:
            raise ConfigError(f"source {source}: no .binary files in {folder}")

        def merl_tables(names: Sequence[str]) -> Iterator[tuple[str, _Fill]]:
            for name in names:

                def fill(out: np.ndarray, path=files[name]) -> None:
                    b = merl.load(path)
                    out[...] = b.values if b.grid == grid else resample(b, grid)

                yield name, fill

        return _Plan(list(files), {n: p.name for n, p in files.items()}, merl_tables)

    if source.kind == "nbrdf":
        path = source.path
        names = nbrdf.list_materials(path)

        def nbrdf_tables(wanted: Sequence[str]) -> Iterator[tuple[str, _Fill]]:
            for net in nbrdf.iter_networks(path, wanted):

                def fill(out: np.ndarray, net=net) -> None:
                    nbrdf.decode_values(net, grid, out=out, invalid=0.0)

                yield net.name, fill

        return _Plan(names, {n: f"{Path(path).name}:{n}" for n in names}, nbrdf_tables)

    raise ConfigError(f"source {source}: unknown kind {source.kind!r}")


def resample(brdf: TabulatedBrdf, grid: Grid, *, chunk: int = 1 << 17) -> np.ndarray:
    """A table's values at another grid's lower-edge positions, trilinearly.

    Parameters
    ----------
    brdf : TabulatedBrdf
    grid : Grid
        Target layout.
    chunk : int, keyword-only
        Bins interpolated per step.

    Returns
    -------
    ndarray, shape (3, n_th, n_td, n_pd), float64
        NaN outside ``grid.valid`` and where no source neighbour is measured. Where the
        target positions coincide with source positions (a target grid that divides the
        source grid) this picks the source values.
    """
    th, td, pd = grid.positions()
    flat = np.full((3, grid.size), np.nan)
    idx = np.flatnonzero(grid.valid.ravel())
    i_th, i_td, i_pd = grid.unravel(idx)
    for s in range(0, idx.size, chunk):
        sl = slice(s, s + chunk)
        flat[:, idx[sl]] = brdf.eval_angles_trilinear(th[i_th[sl]], td[i_td[sl]], pd[i_pd[sl]]).T
    return flat.reshape(3, *grid.shape)


def split_names(names: str | Iterable[str] | None) -> list[str]:
    """Names from strings that may each hold several, comma-separated (order kept, no repeats)."""
    if names is None:
        return []
    if isinstance(names, str):
        names = [names]
    out: list[str] = []
    for item in names:
        for n in str(item).split(","):
            n = n.strip()
            if n and n not in out:
                out.append(n)
    return out


# -- the corpus ------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Corpus:
    """A loaded corpus: names, grid and a read-only memory map of the values.

    Parameters
    ----------
    path : Path
        The corpus folder.
    names : tuple of str
        Material names, in row order.
    grid : Grid
    values : np.memmap, shape (n_materials, 3, n_th, n_td, n_pd), float32, mode "r"
        BRDF in 1/sr at lower-edge positions, 0 outside ``grid.valid``.
    meta : dict
        The parsed ``corpus.json``.
    """

    path: Path
    names: tuple[str, ...]
    grid: Grid
    values: np.memmap
    meta: dict = field(repr=False)

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    @cached_property
    def _index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.names)}

    @property
    def valid(self) -> np.ndarray:
        """Bool mask (n_th, n_td, n_pd) of the bins that hold values (``grid.valid``)."""
        return self.grid.valid

    @property
    def identity(self) -> str:
        """SHA-256 (hex) of ``values.f32``: what plans record to name the corpus they came from."""
        return str(self.meta["sha256"])

    @property
    def source(self) -> str:
        """The source the corpus was built from (``"nbrdf:…"``, ``"synthetic"``, …)."""
        return str(self.meta["source"])

    @property
    def excluded(self) -> tuple[str, ...]:
        """Names the source held that were left out."""
        return tuple(self.meta.get("excluded", ()))

    def index(self, key: str | int) -> int:
        """Row of a material given by name or (possibly negative) index.

        Raises
        ------
        ConfigError
            Unknown name or index out of range.
        """
        if isinstance(key, int | np.integer):
            if not -len(self) <= key < len(self):
                raise ConfigError(f"{self.path}: no material #{key} ({len(self)} materials)")
            return int(key) % len(self)
        try:
            return self._index[key]
        except KeyError:
            close = difflib.get_close_matches(str(key), self.names, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"{self.path}: no material {key!r} in the corpus{hint}") from None

    def indices(self, keys: Iterable[str | int] | None = None) -> np.ndarray:
        """Rows of several materials (all when ``keys`` is None), shape (k,), intp."""
        if keys is None:
            return np.arange(len(self))
        return np.array([self.index(k) for k in keys], dtype=np.intp)

    def brdf(self, key: str | int) -> TabulatedBrdf:
        """One material as a float64 table, NaN outside ``grid.valid``."""
        i = self.index(key)
        values = np.array(self.values[i], dtype=np.float64)
        values[:, ~self.grid.valid] = np.nan
        meta = {"source": f"{self.path}#{self.names[i]}", "tabulation": self.meta["tabulation"]}
        return TabulatedBrdf(values, name=self.names[i], meta=meta)

    def matrix(
        self,
        channel: int | None = None,
        *,
        materials: Iterable[str | int] | None = None,
        dtype: np.dtype | type = np.float32,
    ) -> np.ndarray:
        """Values of the valid bins as a dense matrix, one row per material.

        Parameters
        ----------
        channel : int or None
            0, 1, 2 for R, G, B; None for all three.
        materials : iterable of str or int, keyword-only
            Rows to take, in that order (default all).
        dtype : dtype, keyword-only

        Returns
        -------
        ndarray
            Shape (k, n_valid) for one channel, (k, 3, n_valid) for all; columns are the
            valid bins in flat C order (``np.flatnonzero(grid.valid)``).
        """
        rows = self.indices(materials)
        valid = np.flatnonzero(self.grid.valid.ravel())
        chans = [channel] if channel is not None else [0, 1, 2]
        out = np.empty((rows.size, len(chans), valid.size), dtype=dtype)
        for r, i in enumerate(rows):  # one material at a time: memory = the output
            block = self.values[i].reshape(3, -1)
            for c, ch in enumerate(chans):
                out[r, c] = block[ch, valid]
        return out[:, 0] if channel is not None else out

    def summary(self) -> dict:
        """JSON-able facts: path, count, grid, source, excluded, sizes, identity."""
        return {
            "path": str(self.path),
            "materials": len(self),
            "names": list(self.names),
            "grid": list(self.grid.shape),
            "source": self.source,
            "excluded": list(self.excluded),
            "dtype": self.meta["dtype"],
            "tabulation": self.meta["tabulation"],
            "created": self.meta.get("created"),
            "bytes": int(self.values.nbytes),
            "sha256": self.identity,
        }


# -- build -----------------------------------------------------------------------------------------


def build(
    source: str | Source,
    out_dir: str | os.PathLike,
    *,
    exclude: str | Iterable[str] = (),
    grid: Grid = MERL_GRID,
    progress: MaterialProgress | None = None,
) -> Corpus:
    """Tabulate every material of a source onto ``grid`` and write a corpus folder.

    Parameters
    ----------
    source : str or Source
        ``"synthetic[:N]"``, ``"merl:DIR"`` or ``"nbrdf:ZIP"`` (see the module notes).
    out_dir : path-like
        The corpus folder; created if missing. An existing corpus there is replaced; other
        files are left alone.
    exclude : str or iterable of str, keyword-only
        Material names to leave out (commas separate names within a string).
    grid : Grid, keyword-only
    progress : callable, keyword-only
        ``progress(done, total, name)`` after each material.

    Returns
    -------
    Corpus
        The corpus just written, loaded.

    Raises
    ------
    ConfigError
        Bad source, an excluded name the source does not hold, nothing left to build.
    FormatError
        A source file is malformed or yields non-finite values.
    """
    src = parse_source(source)
    out_dir = Path(out_dir)
    plan = _open_source(src, grid)
    excluded = split_names(exclude)
    for n in excluded:
        if n not in plan.origins:
            close = difflib.get_close_matches(n, plan.names, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"cannot leave out {n!r}: source {src} has no such material{hint}")
    names = [n for n in plan.names if n not in set(excluded)]
    if not names:
        raise ConfigError(f"source {src}: every material is excluded, nothing to build")
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"{out_dir}: exists and is not a folder")
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        return _write(src, out_dir, plan, names, excluded, grid, progress)
    except BaseException:
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()  # a failed first build leaves no empty folder behind
        raise


def _write(src, out_dir: Path, plan, names, excluded, grid: Grid, progress) -> Corpus:
    """:func:`build`'s writing part, into an existing folder."""
    _remove_stale_temporaries(out_dir)

    token = f"{os.getpid()}-{secrets.token_hex(4)}"
    tmp_values = out_dir / f".{VALUES_NAME}.tmp-{token}"
    tmp_json = out_dir / f".{JSON_NAME}.tmp-{token}"
    per = 3 * grid.size * DTYPE.itemsize
    valid = grid.valid
    digest = hashlib.sha256()
    zero_filled: dict[str, int] = {}
    try:
        with open(tmp_values, "wb") as f:
            f.truncate(per * len(names))
        for i, (name, fill) in enumerate(plan.tables(names)):
            mm = np.memmap(tmp_values, DTYPE, mode="r+", offset=i * per, shape=(3, *grid.shape))
            try:
                fill(mm)
                good = np.isfinite(mm)
                bad_valid = int(np.count_nonzero(~good.all(axis=0) & valid))
                if bad_valid:
                    if np.isinf(mm).any():
                        raise FormatError(f"source {src}: material {name!r} has infinite values")
                    zero_filled[name] = bad_valid  # unmeasured bins of a measured file
                mm[~good] = 0.0
                mm[:, ~valid] = 0.0
                mm.flush()
                digest.update(memoryview(mm).cast("B"))
            finally:
                del mm  # unmap: the pages written leave this process's memory
            if progress is not None:
                progress(i + 1, len(names), name)
        fsync_file(tmp_values)
        meta = {
            "format": FORMAT,
            "schema": SCHEMA,
            "names": names,
            "grid": list(grid.shape),
            "source": str(src),
            "source_kind": src.kind,
            "origins": [plan.origins[n] for n in names],
            "excluded": excluded,
            "dtype": "float32",
            "byteorder": "little",
            "layout": "C order (material, channel RGB, theta_h, theta_d, phi_d)",
            "units": "1/sr",
            "tabulation": TABULATION,
            "invalid": "0 outside grid.valid (both directions above the horizon at bin centres)",
            "zero_filled": zero_filled,
            "values_file": VALUES_NAME,
            "values_bytes": per * len(names),
            "sha256": digest.hexdigest(),
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        }
        with open(tmp_json, "w", encoding="utf-8") as f:
            json.dump(meta, f, indent=1)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        # Commit: first retire any old corpus.json so that no moment pairs it with new values.
        (out_dir / JSON_NAME).unlink(missing_ok=True)
        os.replace(tmp_values, out_dir / VALUES_NAME)
        os.replace(tmp_json, out_dir / JSON_NAME)
        fsync_dir(out_dir)
    finally:
        tmp_values.unlink(missing_ok=True)
        tmp_json.unlink(missing_ok=True)
    return load(out_dir)


def _remove_stale_temporaries(out_dir: Path) -> None:
    """Delete temporaries of builds whose process is gone (killed before cleaning up)."""
    for p in out_dir.glob(".*.tmp-*"):
        try:
            pid = int(p.name.rsplit(".tmp-", 1)[1].split("-", 1)[0])
        except (IndexError, ValueError):
            continue
        if pid == os.getpid() or _alive(pid):
            continue
        with contextlib.suppress(OSError):
            p.unlink()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, but not ours
        return True
    return True


# -- load ------------------------------------------------------------------------------------------


def load(path: str | os.PathLike) -> Corpus:
    """Open a corpus folder; the values are memory-mapped read-only.

    Raises
    ------
    FormatError
        Missing folder or files, bad JSON, wrong format or schema version, inconsistent
        fields, or a ``values.f32`` whose size does not match; the message names the file.
    """
    path = Path(path)
    if not path.is_dir():
        what = "no such folder" if not path.exists() else "not a folder"
        raise FormatError(f"{path}: {what}, expected a corpus folder")
    jpath = path / JSON_NAME
    if not jpath.is_file():
        raise FormatError(f"{path}: not a corpus (no {JSON_NAME}; build one with corpus build)")
    try:
        meta = json.loads(jpath.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise FormatError(f"{jpath}: not valid JSON ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise FormatError(f"{jpath}: not a brdflab corpus description (format is not {FORMAT!r})")
    if meta.get("schema") != SCHEMA:
        raise FormatError(
            f"{jpath}: schema version {meta.get('schema')!r}, this brdflab reads version {SCHEMA}"
        )
    names = meta.get("names")
    if (
        not isinstance(names, list)
        or not names
        or not all(isinstance(n, str) and n for n in names)
        or len(set(names)) != len(names)
    ):
        raise FormatError(f"{jpath}: 'names' must be a non-empty list of unique names")
    shape = meta.get("grid")
    if (
        not isinstance(shape, list)
        or len(shape) != 3
        or not all(isinstance(n, int) and n >= 1 for n in shape)
    ):
        raise FormatError(f"{jpath}: 'grid' must be three positive integers, got {shape!r}")
    if meta.get("dtype") != "float32" or meta.get("byteorder", "little") != "little":
        raise FormatError(f"{jpath}: dtype {meta.get('dtype')!r}, expected little-endian float32")
    for key in ("tabulation", "source", "sha256"):
        if not isinstance(meta.get(key), str):
            raise FormatError(f"{jpath}: missing {key!r}")
    grid = Grid(*shape)
    vpath = path / str(meta.get("values_file", VALUES_NAME))
    if vpath.parent != path:
        raise FormatError(f"{jpath}: 'values_file' must name a file inside the corpus folder")
    if not vpath.is_file():
        raise FormatError(f"{path}: corpus values missing ({vpath.name} not found)")
    expected = len(names) * 3 * grid.size * DTYPE.itemsize
    size = vpath.stat().st_size
    if size != expected:
        raise FormatError(
            f"{vpath}: {size} bytes, but {len(names)} materials on grid {grid} need {expected}"
            f"{' (truncated)' if size < expected else ''}"
        )
    values = np.memmap(vpath, DTYPE, mode="r", shape=(len(names), 3, *grid.shape))
    return Corpus(path, tuple(names), grid, values, meta)
