"""Neural-BRDF networks (Sztrajman et al., CGF 2021) read from Keras h5 files, decoded with numpy.

Each network is a small MLP fitted to one MERL material:
Dense 6→21 (ReLU), Dense 21→21 (ReLU), Dense 21→3 (linear), then ``exp(x) − 1``. Its input is
the half vector and the difference vector in Cartesian form with φh = 0,
``(sin θh, 0, cos θh, sin θd cos φd, sin θd sin φd, cos θd)``; its output is the RGB BRDF in
1/sr. It was trained only where both directions are above the horizon, so bins that hold no such
point (outside ``grid.reachable``) are left unmeasured (NaN) and small negative outputs are
clamped to 0.

Tabulation convention
---------------------
:func:`decode` evaluates the network at the grid's **lower-edge** positions
(``core.grid.Grid.positions``: θh = (i/n_th)²·π/2, θd = j/n_td·π/2, φd = k/n_pd·π), the
positions at which the fitting code's interpolation placed the MERL values; on the MERL grid
this gives back the table the network was fitted to. Bin centres would change gold-paint by
~27 % relative RMS. A bin whose lower edge is below the horizon but that holds valid points
elsewhere (2,612 of MERL's bins, near grazing) is evaluated at a valid point inside it
(``Grid.tabulation_points``), so that every direction pair above the horizon reads a value.
The tables carry ``meta["tabulation"] = "lower-edge"``.

Files are read either from the zip the networks are published in
(``merl_nbrdf/<material>.h5`` beside the ``.json`` architecture, read in memory) or from a
single ``.h5``. Weights are looked up under ``dense_N/dense_N/kernel:0`` and ``bias:0``
(optionally below ``model_weights/``, as Keras writes whole models); nothing is executed.
"""

from __future__ import annotations

import difflib
import io
import os
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import h5py
import numpy as np

from core.brdf import TabulatedBrdf
from core.errors import ConfigError, FormatError
from core.grid import MERL_GRID, TABULATION, Grid

#: Layer names and the (kernel, bias) shapes of the published architecture.
LAYERS: tuple[tuple[str, tuple[int, int]], ...] = (
    ("dense_1", (6, 21)),
    ("dense_2", (21, 21)),
    ("dense_3", (21, 3)),
)

#: Bins evaluated per step (whole θh rows, at least one); temporaries ~CHUNK·21·4 bytes.
CHUNK = 1 << 14

#: Outputs below 0 are clamped to this (the fit's small undershoots near zero).
FLOOR = 0.0


@dataclass(frozen=True, eq=False)
class Network:
    """The weights of one Neural-BRDF network.

    Parameters
    ----------
    name : str
        Material name (the h5 file's stem, e.g. ``"gold-paint"``).
    kernels : tuple of ndarray
        float32 kernels of shapes (6, 21), (21, 21), (21, 3) (Keras layout: ``x @ kernel``).
    biases : tuple of ndarray
        float32 biases of shapes (21,), (21,), (3,).
    source : str
        Where the weights were read, ``"ZIP:MEMBER"`` or the h5 path.
    """

    name: str
    kernels: tuple[np.ndarray, np.ndarray, np.ndarray]
    biases: tuple[np.ndarray, np.ndarray, np.ndarray]
    source: str = ""
    _cast: dict = field(default_factory=dict, repr=False, compare=False)

    def weights(self, dtype: np.dtype | type = np.float32) -> tuple[np.ndarray, ...]:
        """``(K1, b1, K2, b2, K3, b3)`` cast to ``dtype`` (cached per dtype)."""
        key = np.dtype(dtype).str
        if key not in self._cast:
            self._cast[key] = tuple(
                np.ascontiguousarray(a, dtype=dtype)
                for pair in zip(self.kernels, self.biases, strict=True)
                for a in pair
            )
        return self._cast[key]

    def __call__(self, x: np.ndarray, *, dtype: np.dtype | type = np.float32) -> np.ndarray:
        """Evaluate the MLP on encoded inputs.

        Parameters
        ----------
        x : ndarray, shape (N, 6)
            Inputs as built by :func:`encode`.
        dtype : dtype, keyword-only
            Arithmetic precision (the weights are float32).

        Returns
        -------
        ndarray, shape (N, 3)
            RGB BRDF in 1/sr, ``exp(y) − 1`` of the last layer, negatives clamped to 0.
        """
        k1, b1, k2, b2, k3, b3 = self.weights(dtype)
        h = np.maximum(np.asarray(x, dtype=dtype) @ k1 + b1, 0)
        return _tail(h, k2, b2, k3, b3)


def encode(theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray) -> np.ndarray:
    """Network inputs for half/diff angles.

    Parameters
    ----------
    theta_h, theta_d, phi_d : array_like, broadcastable
        Radians.

    Returns
    -------
    ndarray, shape (N, 6), float64
        ``(sin θh, 0, cos θh, sin θd cos φd, sin θd sin φd, cos θd)``, N the broadcast size.
    """
    th, td, pd = (
        np.ravel(a).astype(np.float64) for a in np.broadcast_arrays(theta_h, theta_d, phi_d)
    )
    st = np.sin(td)
    return np.stack(
        [np.sin(th), np.zeros_like(th), np.cos(th), st * np.cos(pd), st * np.sin(pd), np.cos(td)],
        axis=-1,
    )


def evaluate(
    network: Network,
    theta_h: np.ndarray,
    theta_d: np.ndarray,
    phi_d: np.ndarray,
    *,
    dtype: np.dtype | type = np.float32,
) -> np.ndarray:
    """The network's BRDF at arbitrary half/diff angles (radians, broadcastable) → (N, 3) 1/sr."""
    return network(encode(theta_h, theta_d, phi_d), dtype=dtype)


# -- reading ---------------------------------------------------------------------------------------


def list_materials(path: str | os.PathLike) -> list[str]:
    """Material names in a Neural-BRDF zip (sorted), or ``[stem]`` for a single ``.h5``.

    Raises
    ------
    FormatError
        The file is missing, neither a zip nor an HDF5 file, or a zip without ``.h5`` members.
    """
    path = Path(path)
    if _is_zip(path):
        with _open_zip(path) as z:
            return sorted(_members(z, path))
    _check_h5(path)
    return [path.stem]


def load_network(path: str | os.PathLike, name: str | None = None) -> Network:
    """Read one network from a zip (``name`` required when it holds several) or a ``.h5`` file.

    Raises
    ------
    FormatError
        Not a zip or HDF5 file, missing datasets, wrong kernel or bias shapes.
    ConfigError
        ``name`` is not in the zip, or a zip of several materials was given without a name.
    """
    path = Path(path)
    if not _is_zip(path):
        _check_h5(path)
        if name is not None and name != path.stem:
            raise ConfigError(f"{path}: holds the network of {path.stem!r}, not {name!r}")
        return _read_h5(path, path.stem, str(path))
    if name is None:
        names = list_materials(path)
        if len(names) != 1:
            raise ConfigError(f"{path}: holds {len(names)} materials; name the one to load")
        name = names[0]
    return next(iter_networks(path, [name]))


def iter_networks(path: str | os.PathLike, names: Iterable[str] | None = None) -> Iterator[Network]:
    """Yield the networks of a zip (all, sorted by name, or ``names`` in the order given).

    A single ``.h5`` yields its one network. Unknown names raise :class:`ConfigError` before
    anything is read.
    """
    path = Path(path)
    if not _is_zip(path):
        net = load_network(path)
        wanted = list(names) if names is not None else [net.name]
        check_names(wanted, [net.name], source=str(path))
        yield net
        return
    with _open_zip(path) as z:
        members = _members(z, path)
        wanted = sorted(members) if names is None else list(names)
        check_names(wanted, members, source=str(path))
        for name in wanted:
            member = members[name]
            where = f"{path}:{member}"
            try:
                data = z.read(member)
            except (zipfile.BadZipFile, OSError, EOFError) as err:
                raise FormatError(f"{where}: cannot read from the zip ({err})") from None
            yield _read_h5(io.BytesIO(data), name, where)


def check_names(names: Sequence[str], available: Iterable[str], *, source: str) -> None:
    """Raise :class:`ConfigError` naming the first of ``names`` not in ``available``."""
    available = list(available)
    known = set(available)
    for n in names:
        if n not in known:
            close = difflib.get_close_matches(n, available, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"{source}: no material {n!r}{hint}")


def _is_zip(path: Path) -> bool:
    if not path.exists():
        raise FormatError(f"{path}: no such file")
    if path.is_dir():
        raise FormatError(f"{path}: is a folder, not a Neural-BRDF zip or .h5 file")
    return zipfile.is_zipfile(path)


def _open_zip(path: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise FormatError(f"{path}: not a readable zip ({err})") from None


def _members(z: zipfile.ZipFile, path: Path) -> dict[str, str]:
    members: dict[str, str] = {}
    for info in z.infolist():
        p = PurePosixPath(info.filename)
        if info.is_dir() or p.suffix.lower() != ".h5" or p.name.startswith("."):
            continue
        if p.stem in members:
            raise FormatError(f"{path}: material {p.stem!r} appears twice ({info.filename})")
        members[p.stem] = info.filename
    if not members:
        raise FormatError(f"{path}: no Neural-BRDF .h5 networks in the zip")
    return members


def _check_h5(path: Path) -> None:
    if not h5py.is_hdf5(path):
        raise FormatError(f"{path}: neither a zip of Neural-BRDF networks nor an HDF5 .h5 file")


def _read_h5(source: io.BytesIO | Path, name: str, where: str) -> Network:
    kernels, biases = [], []
    try:
        with h5py.File(source, "r") as f:
            root = f.get("model_weights", f)
            for layer, shape in LAYERS:
                for part, want in (("kernel", shape), ("bias", shape[1:])):
                    key = f"{layer}/{layer}/{part}:0"
                    if key not in root:
                        raise FormatError(f"{where}: missing dataset {key}")
                    ds = root[key]
                    if not isinstance(ds, h5py.Dataset) or ds.shape != want:
                        got = getattr(ds, "shape", "a group")
                        raise FormatError(f"{where}: {key} has shape {got}, expected {want}")
                    arr = np.asarray(ds[()], dtype=np.float32)
                    if not np.all(np.isfinite(arr)):
                        raise FormatError(f"{where}: {key} holds NaN or infinite weights")
                    arr.setflags(write=False)
                    (kernels if part == "kernel" else biases).append(arr)
    except OSError as err:
        raise FormatError(f"{where}: not a readable HDF5 file ({err})") from None
    return Network(name, tuple(kernels), tuple(biases), source=where)  # type: ignore[arg-type]


# -- decoding --------------------------------------------------------------------------------------


def decode(
    network: Network, grid: Grid = MERL_GRID, *, dtype: np.dtype | type = np.float32
) -> TabulatedBrdf:
    """Tabulate a network on a grid at the lower-edge positions.

    Parameters
    ----------
    network : Network
    grid : Grid
        Bin layout; MERL's (90, 90, 180) by default.
    dtype : dtype, keyword-only
        Arithmetic precision of the evaluation; float32 matches the precision of the weights.

    Returns
    -------
    TabulatedBrdf
        float64 values (3, n_th, n_td, n_pd) in 1/sr, NaN outside ``grid.reachable``;
        ``meta`` records the source, model and ``"tabulation": "lower-edge"``.
    """
    values = decode_values(network, grid, dtype=dtype, out=np.empty((3, *grid.shape)))
    meta = {
        "source": network.source,
        "model": "neural-brdf",
        "tabulation": TABULATION,
        "invalid": "nan",
    }
    return TabulatedBrdf(values, name=network.name, meta=meta)


def decode_values(
    network: Network,
    grid: Grid = MERL_GRID,
    *,
    dtype: np.dtype | type = np.float32,
    out: np.ndarray | None = None,
    invalid: float = np.nan,
) -> np.ndarray:
    """Tabulate a network into an array (a memory map, say), chunked to bound memory.

    Parameters
    ----------
    network : Network
    grid : Grid
    dtype : dtype, keyword-only
        Arithmetic precision.
    out : ndarray, shape (3, n_th, n_td, n_pd), keyword-only
        Written in place when given (any float dtype, C-contiguous); else a new ``dtype`` array.
    invalid : float, keyword-only
        Value of bins outside ``grid.reachable`` (NaN, or 0 for corpora).

    Returns
    -------
    ndarray, shape (3, n_th, n_td, n_pd)
        ``out``, BRDF in 1/sr at the grid's tabulation points (lower edges where valid).

    Raises
    ------
    FormatError
        The network produces NaN or infinite values (corrupt weights).
    """
    if out is None:
        out = np.empty((3, *grid.shape), dtype=dtype)
    if out.shape != (3, *grid.shape) or not out.flags.c_contiguous:
        raise ValueError(f"out must be C-contiguous of shape {(3, *grid.shape)}, got {out.shape}")
    k1, b1, k2, b2, k3, b3 = network.weights(dtype)
    th, td, pd = grid.positions()
    # The first layer is separable: the half vector depends on θh alone, the difference vector
    # on (θd, φd) alone, so its pre-activation is a sum of two small tables.
    half = encode(th, 0.0, 0.0)[:, :3].astype(dtype)
    diff = encode(0.0, td[:, None], pd[None, :])[:, 3:].astype(dtype)
    pre_h = half @ k1[:3]  # (n_th, 21)
    pre_d = diff @ k1[3:] + b1  # (n_td·n_pd, 21)
    # Whole θh rows are evaluated, invalid bins included (~24 % more arithmetic), because
    # gathering only the valid bins costs more than it saves; invalid bins are overwritten.
    n_dd = grid.n_td * grid.n_pd
    rows = max(1, CHUNK // n_dd)
    buf = np.empty((rows, n_dd, pre_h.shape[1]), dtype=dtype)
    ok = True
    for i0 in range(0, grid.n_th, rows):
        i1 = min(i0 + rows, grid.n_th)
        h = buf[: i1 - i0]
        np.add(pre_d[None, :, :], pre_h[i0:i1, None, :], out=h)
        np.maximum(h, 0, out=h)
        y = _tail(h.reshape(-1, h.shape[-1]), k2, b2, k3, b3)
        ok &= bool(np.isfinite(y[grid.reachable[i0:i1].ravel()]).all())
        out[:, i0:i1] = y.T.reshape(3, i1 - i0, grid.n_td, grid.n_pd)
    # The few bins whose lower edge is below the horizon but that hold valid points elsewhere:
    # at a valid point inside (Grid.tabulation_points), where the network was trained.
    pth, ptd, ppd = grid.tabulation_points()
    moved = (pth != th[:, None, None]) | (ptd != td[None, :, None]) | (ppd != pd[None, None, :])
    if moved.any():
        y = evaluate(network, pth[moved], ptd[moved], ppd[moved], dtype=dtype)
        ok &= bool(np.isfinite(y).all())
        out[:, moved] = y.T
    if not ok:
        where = network.source or network.name
        raise FormatError(f"{where}: the network produces NaN or infinite values")
    out[:, ~grid.reachable] = invalid
    return out


def _tail(
    h: np.ndarray, k2: np.ndarray, b2: np.ndarray, k3: np.ndarray, b3: np.ndarray
) -> np.ndarray:
    """Layers 2 and 3 and the output map, from the first layer's activations (N, 21)."""
    h = h @ k2
    h += b2
    np.maximum(h, 0, out=h)
    y = h @ k3
    y += b3
    with np.errstate(over="ignore"):
        np.expm1(y, out=y)
    np.maximum(y, FLOOR, out=y)
    return y
