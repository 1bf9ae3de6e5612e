"""Sampling plans: which bins (and channels) a scan must measure, as ``.npz`` files.

A plan file holds plain arrays only (no pickle):

- ``bins``: int64 (n,), flat bin indices ``iφd + n_φd·(iθd + n_θd·iθh)``;
- ``channels``: int8 (n,), 0/1/2 for a single channel, −1 for all three;
- ``grid``: int64 (3,), the grid shape;
- ``meta``: a JSON string — name, method, corpus identity, options, created;
- any method data (``cwb_indices`` for the CWB, ``rows`` ...), named ``data_<key>``.

Plans live in a plan folder: ``$BRDFLAB_PLANS`` if set, else the user data folder
(platformdirs), overridable per command; ``--plan`` takes a name or a path.
"""

from __future__ import annotations

import datetime as _dt
import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.atomic import atomic_write
from core.errors import ConfigError, FormatError
from core.grid import Grid

SCHEMA = 1
ALL_CHANNELS = -1
#: The built-in plan that needs no file: every valid bin of the grid.
DENSE = "dense"
#: The key of a photo plan's arm angles in ``Plan.data`` (degrees): a scan photographs those.
ARM_ANGLES = "arm_angles_deg"


@dataclass
class Plan:
    """A set of bins to measure.

    Attributes
    ----------
    name : str
    method : str
        What the plan is for: ``cwb``, ``lincomb``, ``dense``, ...
    grid : Grid
    bins : ndarray of int64, shape (n,)
    channels : ndarray of int8, shape (n,)
        0, 1, 2 for one channel, ``ALL_CHANNELS`` (−1) for all three.
    data : dict of str → ndarray
        Method data the reconstruction needs (numeric arrays only).
    meta : dict
        JSON-able provenance: corpus identity, options.
    """

    name: str
    method: str
    grid: Grid
    bins: np.ndarray
    channels: np.ndarray | None = None
    data: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.bins = np.asarray(self.bins, dtype=np.int64)
        if self.channels is None:
            self.channels = np.full(self.bins.shape, ALL_CHANNELS, dtype=np.int8)
        self.channels = np.asarray(self.channels, dtype=np.int8)
        if self.bins.ndim != 1 or self.channels.shape != self.bins.shape:
            raise ValueError("plan bins and channels must be 1-D arrays of the same length")
        if self.bins.size and (self.bins.min() < 0 or self.bins.max() >= self.grid.size):
            raise ValueError(f"plan {self.name}: bin index outside the {self.grid} grid")
        if np.any((self.channels < ALL_CHANNELS) | (self.channels > 2)):
            raise ValueError(f"plan {self.name}: channels must be -1, 0, 1 or 2")

    @property
    def n_samples(self) -> int:
        """Scalar measurements: one per single-channel row, three per all-channel row."""
        return int(np.sum(np.where(self.channels == ALL_CHANNELS, 3, 1)))

    def bin_mask(self) -> np.ndarray:
        """Bool array ``grid.shape``: bins the plan measures in any channel."""
        m = np.zeros(self.grid.size, dtype=bool)
        m[self.bins] = True
        return m.reshape(self.grid.shape)

    def channel_mask(self) -> np.ndarray:
        """Bool array (3, *grid.shape): the (channel, bin) pairs the plan measures."""
        m = np.zeros((3, self.grid.size), dtype=bool)
        every = self.channels == ALL_CHANNELS
        m[:, self.bins[every]] = True
        one = ~every
        m[self.channels[one].astype(np.intp), self.bins[one]] = True
        return m.reshape(3, *self.grid.shape)

    def summary(self) -> dict:
        return {
            "name": self.name,
            "method": self.method,
            "grid": list(self.grid.shape),
            "bins": int(np.unique(self.bins).size),
            "samples": self.n_samples,
            **{k: v for k, v in self.meta.items() if k not in ("name", "method")},
        }

    # -- files -----------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Write the plan as ``.npz`` (atomically)."""
        meta = {
            "schema": SCHEMA,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            **self.meta,
            "name": self.name,
            "method": self.method,
        }
        arrays = {
            "bins": self.bins,
            "channels": self.channels,
            "grid": np.asarray(self.grid.shape, dtype=np.int64),
            "meta": np.asarray(json.dumps(meta)),
            **{f"data_{k}": np.asarray(v) for k, v in self.data.items()},
        }
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        return atomic_write(path, buf.getvalue())


def corpus_folder(plan: Plan | None) -> str | None:
    """The corpus folder a plan was made from, if it names one (``brdflab analyze``'s plans
    keep it under ``"corpus"``; lincomb and PCA plans keep the identity there)."""
    made = plan.meta.get("corpus") if plan is not None else None
    return str(made) if made and "/" in str(made) else None


def load(path: str | os.PathLike) -> Plan:
    """Read a plan file; a FormatError names the file and what is wrong."""
    path = Path(path)
    if path.is_dir():
        raise FormatError(f"{path}: a folder, not a plan file")
    if not path.is_file():
        raise FormatError(f"{path}: no such plan file")
    if not zipfile.is_zipfile(path):
        # np.load would take other bytes for a pickle and say so, which misleads.
        raise FormatError(f"{path}: not a plan file (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise FormatError(f"{path}: not a plan file ({err})") from None
    missing = [k for k in ("bins", "channels", "grid", "meta") if k not in arrays]
    if missing:
        raise FormatError(f"{path}: not a plan file (missing {', '.join(missing)})")
    try:
        meta = json.loads(str(arrays["meta"]))
        grid = Grid(*(int(g) for g in arrays["grid"]))
    except (ValueError, TypeError) as err:
        raise FormatError(f"{path}: bad plan metadata ({err})") from None
    if not isinstance(meta, dict):
        raise FormatError(f"{path}: bad plan metadata (not a JSON object)")
    if meta.get("schema") != SCHEMA:
        raise FormatError(
            f"{path}: plan schema {meta.get('schema')!r}, this brdflab reads {SCHEMA}"
        )
    data = {k[5:]: v for k, v in arrays.items() if k.startswith("data_")}
    try:
        return Plan(
            name=meta.get("name", path.stem),
            method=meta.get("method", "unknown"),
            grid=grid,
            bins=arrays["bins"],
            channels=arrays["channels"],
            data=data,
            meta={k: v for k, v in meta.items() if k not in ("name", "method", "schema")},
        )
    except ValueError as err:
        raise FormatError(f"{path}: {err}") from None


def plan_folder(override: str | os.PathLike | None = None) -> Path:
    """Where named plans live: ``override``, else ``$BRDFLAB_PLANS``, else the user data folder."""
    if override is not None:
        return Path(override)
    env = os.environ.get("BRDFLAB_PLANS")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_data_dir("brdflab")) / "plans"


def resolve(spec: str | os.PathLike, *, folder: str | os.PathLike | None = None) -> Path:
    """A ``--plan`` argument (a path, or a name in the plan folder) → the plan file."""
    p = Path(spec)
    if p.suffix == ".npz" or p.exists():
        return p
    candidate = plan_folder(folder) / f"{spec}.npz"
    if candidate.is_file():
        return candidate
    known = ", ".join(sorted(q.stem for q in plan_folder(folder).glob("*.npz"))) or "none"
    raise ConfigError(f"no plan named {spec!r} in {plan_folder(folder)} (plans there: {known})")


def resolve_plan(
    spec: str | Path | Plan,
    *,
    folder: str | Path | None = None,
    grid: Grid | None = None,
    dense_grid: Grid | None = None,
) -> Plan:
    """A ``--plan`` argument as a :class:`Plan`.

    Parameters
    ----------
    spec : str, Path or Plan
        A plan, a path to a ``.npz``, a name in the plan folder, or ``"dense"`` (built now
        when the plan folder has no plan of that name).
    folder : path, keyword-only
        Plan folder override.
    grid : Grid, keyword-only
        Grid of the built-in dense plan (default MERL's); an error with any other plan,
        whose file fixes its grid.
    dense_grid : Grid, keyword-only
        Grid of the built-in dense plan when no ``grid`` is given (the data's, for commands
        that have data); ignored for plan files.
    """
    if isinstance(spec, Plan):
        return spec
    try:
        path = resolve(spec, folder=folder)
    except ConfigError:
        if str(spec) != DENSE:
            raise
        return dense(grid or dense_grid or Grid())
    if grid is not None:
        raise ConfigError(f"--grid goes only with the built-in dense plan, not with {path}")
    return load(path)


def same_plan(a: Plan, b: Plan) -> bool:
    """Whether two plans measure the same (bin, channel) pairs on the same grid."""
    if a.grid != b.grid:
        return False
    return bool(np.array_equal(a.channel_mask(), b.channel_mask()))


def list_plans(folder: str | os.PathLike | None = None) -> list[Path]:
    """Plan files in the plan folder, by name."""
    d = plan_folder(folder)
    return sorted(d.glob("*.npz")) if d.is_dir() else []


def dense(grid: Grid, *, name: str = "dense") -> Plan:
    """Every physically valid bin, all channels."""
    return Plan(name, "dense", grid, np.flatnonzero(grid.valid.ravel()))
