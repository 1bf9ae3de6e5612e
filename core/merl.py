"""MERL ``.binary`` BRDF files: read and write.

Layout (little-endian): three int32 (n_θh, n_θd, n_φd), then 3·n float64,
all red, then all green, then all blue, index ``iφd + n_φd·(iθd + n_θd·iθh)``.
File values are scaled on read by 1/1500, 1.15/1500, 1.66/1500 (R, G, B) into
1/sr; negative file values mark unmeasured bins (NaN in memory, −1 on disk).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from core.atomic import atomic_write
from core.brdf import TabulatedBrdf
from core.errors import BrdflabError, FormatError
from core.grid import MAX_BINS, Grid

SCALE = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
HEADER = np.dtype("<i4")
BODY = np.dtype("<f8")
MISSING = -1.0


def load(path: str | os.PathLike, *, require_merl_dims: bool = False) -> TabulatedBrdf:
    """Read a MERL ``.binary`` file.

    Parameters
    ----------
    path : path-like
    require_merl_dims : bool, keyword-only
        Refuse any grid other than (90, 90, 180), as other readers do.

    Returns
    -------
    TabulatedBrdf
        Values (3, n_θh, n_θd, n_φd) in 1/sr, NaN where the file holds a negative value.

    Raises
    ------
    FormatError
        Wrong dimensions, truncated body, trailing bytes, NaN or infinite values;
        the message names the file and the problem.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FormatError(f"{path}: is a folder, not a MERL .binary file") from None
    if len(data) < 12:
        raise FormatError(f"{path}: truncated header ({len(data)} bytes, a MERL file needs 12)")
    dims = np.frombuffer(data, HEADER, count=3)
    if np.any(dims < 1) or np.any(dims > MAX_BINS):
        raise FormatError(f"{path}: implausible dimensions {tuple(int(d) for d in dims)}")
    grid = Grid(*(int(d) for d in dims))
    if require_merl_dims and grid.shape != (90, 90, 180):
        raise FormatError(f"{path}: dimensions {grid.shape} are not MERL's (90, 90, 180)")
    expected = 12 + 3 * grid.size * BODY.itemsize
    if len(data) < expected:
        raise FormatError(
            f"{path}: truncated: {len(data)} bytes, dimensions {grid.shape} need {expected}"
        )
    if len(data) > expected:
        raise FormatError(
            f"{path}: {len(data) - expected} trailing bytes after the {grid.shape} table"
        )
    body = np.frombuffer(data, BODY, offset=12).reshape(3, *grid.shape)
    finite = np.isfinite(body)
    if not finite.all():
        bad = np.argwhere(~finite)[0]
        raise FormatError(
            f"{path}: {int((~finite).sum())} NaN or infinite values "
            f"(first at channel {bad[0]}, bin {tuple(int(b) for b in bad[1:])})"
        )
    values = body * SCALE[:, None, None, None]
    values[body < 0] = np.nan
    values.setflags(write=False)  # frozen here, so TabulatedBrdf need not copy it
    return TabulatedBrdf(values, name=path.stem, meta={"source": str(path)}, _file_body=body)


def _parts(brdf: TabulatedBrdf) -> tuple[bytes, np.ndarray]:
    """Header bytes and float64 body (file units) of the MERL file for ``brdf``."""
    if brdf._file_body is not None:
        body = brdf._file_body
    else:
        values = brdf.values
        if np.any(np.isinf(values)):
            raise FormatError(f"{brdf.name or 'BRDF'}: infinite values cannot be written")
        body = values / SCALE[:, None, None, None]
        body = np.where(np.isnan(values) | (values < 0), MISSING, body)
    header = np.asarray(brdf.grid.shape, dtype=HEADER).tobytes()
    return header, np.ascontiguousarray(body, dtype=BODY)


def encode(brdf: TabulatedBrdf) -> bytes:
    """The bytes of a MERL file for ``brdf`` (see :func:`save`)."""
    header, body = _parts(brdf)
    return header + body.tobytes()


def save(brdf: TabulatedBrdf, path: str | os.PathLike) -> Path:
    """Write ``brdf`` as a MERL ``.binary`` file, atomically (temporary name, then rename).

    NaN (unmeasured) bins are written as −1 before scaling. A table loaded from a file
    is written back byte-identical.

    Returns
    -------
    Path
        The path written.
    """
    header, body = _parts(brdf)
    try:
        return atomic_write(path, header, memoryview(body).cast("B"))
    except BrdflabError as err:
        raise FormatError(str(err)) from None
