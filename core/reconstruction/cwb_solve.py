"""CWB sampling points and the sparse solve H C = G (Matusik et al. 2003, section 5).

Choosing the points
-------------------
The paper needs "a set of sampling points that produce linearly independent
equations", as many as CWB coefficients. We build one from the Haar tree, top down.
Inside a box B of the non-standard decomposition, the mean of child octant o is

    M_o = M_B + s^(-3/2) · Σ_{d ∈ D_B} (−1)^{|d ∧ o|} c_d

(D_B the CWB details of B, s its side). Knowing ``need + |D_B|`` child means whose
rows ``[1 | ±1 …]`` are independent determines B's details (and M_B if ``need``),
and every child whose mean is not taken this way gets its mean from B instead. So
each box picks that many children; a picked child with CWB content below it
recurses with ``need = 1``, an unpicked one with ``need = 0``, a picked child without
content costs one sample (a valid bin near its centre), and a picked child wholly
outside the valid region costs nothing: its mean is known to be 0, since the CWB was
learned on tables that are 0 there. The equations are square and independent by
construction — one per CWB coefficient — and local, so the system is well
conditioned. Measured points number |CWB| minus those free zero rows; children with
valid bins are preferred, so free rows are used only where nothing can be measured.

Solving
-------
``H`` has one row per point (a bin, or a box mean for the free rows) and one column
per CWB coefficient; entries are Haar basis values, ~|levels|·7 per row at most.
``scipy.sparse.linalg.splu`` factors it once for the three channels. The paper takes the
coefficients outside the CWB to be zero, so the samples' part outside the CWB aliases into the
solved ones (that, not the sample positions, is most of the error above the representation's). By
default the solve instead subtracts a corpus prior of that part
(:func:`core.reconstruction.cwb.residual_mean`, scaled to the channel) from the samples and adds it
to the result. The inverse transform gives the full table. Optionally the coarsest levels (0–2) come
from a 16³ collapse of the samples, as the paper does.

Missing plan bins
-----------------
A scan never measures every bin, and MERL's own files have holes. A plan bin without a value
(NaN, in any channel) is an unknown, not a 0: its equation is dropped, which leaves the system
under-determined by one direction per missing bin, and the solve takes that direction from a prior
of the missing value, :func:`fill_missing`: linear interpolation along φd between the nearest
measured bins of the same (θh, θd) row (an isotropic BRDF varies least along φd, and not at all at
θh = 0), pull-push of the measured bins where a row has none. Every measured equation is still met
exactly: the measured rows are independent, so the least-squares fit over them has zero residual,
and weighting them (by sample count, say) would change nothing. The square factorisation is the
same.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.grid import Grid
from core.plans import Plan
from core.reconstruction.cwb import CwbAnalysis, from_domain, to_domain
from core.reconstruction.reconstruct import method, pullpush_method
from core.reconstruction.wavelets import haar3, ihaar3, max_levels

_POPCOUNT = np.array([bin(i).count("1") for i in range(8)])
#: (−1)^{|d ∧ o|}: sign of sub-band d (1..7) on child octant o (0..7), bits (x, y, z) = (4, 2, 1).
_SIGN = np.where(_POPCOUNT[np.arange(8)[:, None] & np.arange(8)[None, :]] % 2, -1.0, 1.0)
_OCTANTS = np.array([[(o >> 2) & 1, (o >> 1) & 1, o & 1] for o in range(8)])


@dataclass
class CwbRows:
    """The equations of a CWB plan: one per CWB coefficient.

    Attributes
    ----------
    level : ndarray of int, shape (m,)
        Resolution of each row's box: ``L`` (= log2 n) for a single bin, less for a box mean.
    pos : ndarray of int, shape (m, 3)
        Box position at that resolution (for ``level == L``, the voxel = bin index triple).
    measured : ndarray of bool, shape (m,)
        True for rows that are measurements; False for box means known to be 0.
    """

    level: np.ndarray
    pos: np.ndarray
    measured: np.ndarray


def _detail_boxes(indices: np.ndarray, n: int) -> dict[tuple[int, int, int, int], int]:
    """CWB details grouped by box: (level, px, py, pz) → bitmask of sub-bands (bit d = 1..7)."""
    i, j, k = np.unravel_index(indices[indices > 0], (n, n, n))
    m = np.maximum(np.maximum(i, j), k)
    lev = np.floor(np.log2(m)).astype(int)
    half = 1 << lev
    bx, by, bz = (i >= half), (j >= half), (k >= half)
    px, py, pz = i - bx * half, j - by * half, k - bz * half
    d = bx * 4 + by * 2 + bz
    boxes: dict[tuple[int, int, int, int], int] = {}
    for key, sub in zip(zip(lev, px, py, pz, strict=True), d, strict=True):
        key = tuple(int(v) for v in key)
        boxes[key] = boxes.get(key, 0) | (1 << int(sub))
    return boxes


def _content(boxes: dict, levels: int) -> list[set[tuple[int, int, int]]]:
    """Per level, the boxes with CWB details in them or anywhere below them."""
    content: list[set[tuple[int, int, int]]] = [set() for _ in range(levels + 1)]
    for lev, px, py, pz in boxes:
        for up in range(lev + 1):
            shift = lev - up
            content[up].add((px >> shift, py >> shift, pz >> shift))
    return content


def _valid_cube(grid: Grid, n: int) -> np.ndarray:
    """Bool (n, n, n): the grid's valid bins in the corner of the zero-padded cube."""
    cube = np.zeros((n, n, n), dtype=bool)
    cube[: grid.n_th, : grid.n_td, : grid.n_pd] = grid.valid
    return cube


def _valid_pyramid(
    grid: Grid, n: int, levels: int, measurable: np.ndarray | None = None
) -> list[np.ndarray]:
    """``pyr[ℓ]``: bool (2^ℓ,)*3, whether the box at level ℓ holds any valid bin.

    ``measurable`` (bool, ``grid.shape``) narrows "valid" to the bins a rig can reach.
    """
    cube = _valid_cube(grid, n)
    if measurable is not None:
        cube[: grid.n_th, : grid.n_td, : grid.n_pd] &= np.asarray(measurable, dtype=bool)
    pyr = [cube]
    for _ in range(levels):
        c = pyr[-1]
        h = c.shape[0] // 2
        pyr.append(c.reshape(h, 2, h, 2, h, 2).any(axis=(1, 3, 5)))
    return pyr[::-1]


def _pick(rows: np.ndarray, order: list[list[int]], r: int) -> list[int]:
    """Pick ``r`` independent rows, by class in ``order``, largest residual first."""
    chosen: list[int] = []
    basis: list[np.ndarray] = []
    for cls in order:
        cand = list(cls)
        while cand and len(chosen) < r:
            res = []
            for o in cand:
                v = rows[o].copy()
                for q in basis:
                    v -= (v @ q) * q
                res.append(v)
            norms = [float(np.linalg.norm(v)) for v in res]
            best = int(np.argmax(norms))
            if norms[best] < 1e-9:
                break
            chosen.append(cand.pop(best))
            basis.append(res[best] / norms[best])
        if len(chosen) == r:
            break
    if len(chosen) != r:
        raise AssertionError("Haar rows of a box are always independent")  # pragma: no cover
    return chosen


def _box_sample(
    valid: np.ndarray, score: np.ndarray | None, lev: int, pos: tuple[int, int, int], n: int
) -> tuple:
    """The valid bin of box ``pos`` (level ``lev``) with the least ``score``, as a voxel triple.

    ``score`` (n, n, n) or None (then every bin ties). Ties go to the bin nearest the box
    centre, then to the first in C order, so the choice is deterministic.
    """
    side = n >> lev
    lo = np.array(pos) * side
    box = tuple(slice(a, a + side) for a in lo)
    idx = np.argwhere(valid[box])
    dist = np.sum((idx - (side - 1) / 2.0) ** 2, axis=1)
    if score is None:
        best = idx[np.argmin(dist)]
    else:
        s = score[box][tuple(idx.T)]
        best = idx[np.lexsort((dist, s))[0]]
    return tuple(int(v) for v in lo + best)


def _score_cube(score: np.ndarray | None, grid: Grid, n: int) -> np.ndarray | None:
    """``score`` (grid.shape) placed in the corner of an (n, n, n) cube, or None."""
    if score is None:
        return None
    score = np.asarray(score, dtype=np.float64)
    if score.shape != grid.shape:
        raise ConfigError(f"the sample score has shape {score.shape}, the grid {grid.shape}")
    if not np.all(np.isfinite(score[grid.valid])):
        raise ConfigError("the sample score must be finite at every valid bin")
    cube = np.zeros((n, n, n))
    cube[: grid.n_th, : grid.n_td, : grid.n_pd] = score
    return cube


def select_rows(
    cwb: CwbAnalysis,
    *,
    progress: Callable[[int], None] | None = None,
    measurable: np.ndarray | None = None,
    score: np.ndarray | None = None,
) -> CwbRows:
    """Choose one independent equation per CWB coefficient (module notes).

    Parameters
    ----------
    cwb : CwbAnalysis
        A Haar analysis; its ``indices`` must include the scaling coefficient (index 0).
    progress : callable(boxes_done), keyword-only
    measurable : ndarray of bool, shape ``grid.shape``, keyword-only
        Bins a rig can measure (default: every valid bin). Bins outside it are treated like
        invalid ones (known zeros), so use it with an analysis of tables that are 0 there.
    score : ndarray, shape ``grid.shape``, keyword-only
        Where to sample inside a box without CWB content: the valid bin of least score
        (:func:`core.reconstruction.cwb.residual_energy`, the corpus's energy outside the CWB, puts
        it where the box's mean is best read off one bin). Default: the bin nearest the box centre.
        On the shared MERL set the two measured the same (1.36 % against 1.35 %;
        docs/reconstruction.md), so the centre stays the default.

    Returns
    -------
    CwbRows
    """
    if cwb.wavelet != "haar":
        raise ConfigError(f"the CWB solve needs Haar wavelets, this analysis used {cwb.wavelet!r}")
    n = cwb.n
    levels = max_levels(n)
    indices = np.asarray(cwb.indices)
    if indices.size == 0 or indices[0] != 0:
        indices = np.union1d([0], indices)  # the mean is always solved for
    boxes = _detail_boxes(indices, n)
    content = _content(boxes, levels)
    valid = _valid_pyramid(cwb.grid, n, levels, measurable)
    score_cube = _score_cube(score, cwb.grid, n)
    rows_level: list[int] = []
    rows_pos: list[tuple[int, int, int]] = []
    rows_measured: list[bool] = []
    stack: list[tuple[int, tuple[int, int, int], int]] = [(0, (0, 0, 0), 1)]
    done = 0
    while stack:
        lev, pos, need = stack.pop()
        mask = boxes.get((lev, *pos), 0)
        subs = [d for d in range(1, 8) if mask >> d & 1]
        r = need + len(subs)
        child_lev = lev + 1
        children = [
            tuple(int(2 * p + b) for p, b in zip(pos, _OCTANTS[o], strict=True)) for o in range(8)
        ]
        has_content = [child_lev < levels and c in content[child_lev] for c in children]
        is_free = [not valid[child_lev][c] for c in children]
        picked: set[int] = set()
        if r:
            rows = np.column_stack(([np.ones(8)] if need else []) + [_SIGN[d] for d in subs])
            free = [o for o in range(8) if is_free[o]]
            rest = [o for o in range(8) if not is_free[o]]
            # Children with valid bins first: a free zero row only where no measurement can
            # stand in (on the shared MERL set: 71.8k measured bins, 1.35 % median error,
            # against 69.2k and 1.42 % when free rows come first).
            picked = set(_pick(rows, [rest, free], r))
        for o, child in enumerate(children):
            if has_content[o]:
                stack.append((child_lev, child, int(o in picked)))
            elif o in picked:
                if is_free[o]:
                    rows_level.append(child_lev)
                    rows_pos.append(child)
                    rows_measured.append(False)
                else:
                    voxel = (
                        child
                        if child_lev == levels
                        else _box_sample(valid[levels], score_cube, child_lev, child, n)
                    )
                    rows_level.append(levels)
                    rows_pos.append(voxel)
                    rows_measured.append(True)
        done += 1
        if progress is not None and done % 1000 == 0:
            progress(done)
    return CwbRows(
        level=np.asarray(rows_level, dtype=np.int64),
        pos=np.asarray(rows_pos, dtype=np.int64).reshape(-1, 3),
        measured=np.asarray(rows_measured, dtype=bool),
    )


def design_matrix(rows: CwbRows, indices: np.ndarray, n: int) -> sp.csr_matrix:
    """H: rows × CWB coefficients; entry = mean of the basis function over the row's box.

    Parameters
    ----------
    rows : CwbRows
    indices : ndarray of int64, sorted flat Mallat indices (the CWB, including 0)
    n : int, cube side

    Returns
    -------
    scipy.sparse.csr_matrix, shape (len(rows.level), len(indices))
    """
    levels = max_levels(n)
    m = rows.level.size
    # Every row sees the scaling function, column 0 (indices are sorted and hold 0).
    r_idx, c_idx, vals = [np.arange(m)], [np.zeros(m, np.int64)], [np.full(m, n**-1.5)]
    for lev in range(levels):
        sel = np.flatnonzero(rows.level > lev)
        if sel.size == 0:
            continue
        shift = rows.level[sel] - lev
        box = rows.pos[sel] >> shift[:, None]
        octant = (rows.pos[sel] >> (shift - 1)[:, None]) & 1
        o = octant[:, 0] * 4 + octant[:, 1] * 2 + octant[:, 2]
        half = 1 << lev
        value = float(n >> lev) ** -1.5
        for d in range(1, 8):
            b = _OCTANTS[d]
            flat = np.ravel_multi_index(tuple((box + b * half).T), (n, n, n))
            col = np.searchsorted(indices, flat)
            col = np.minimum(col, indices.size - 1)
            hit = indices[col] == flat
            r_idx.append(sel[hit])
            c_idx.append(col[hit])
            vals.append(value * _SIGN[d][o[hit]])
    H = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(r_idx), np.concatenate(c_idx))),
        shape=(m, indices.size),
    )
    return H


def build_plan(
    cwb: CwbAnalysis,
    *,
    name: str = "cwb",
    meta: dict | None = None,
    measurable: np.ndarray | None = None,
    score: np.ndarray | None = None,
    prior: np.ndarray | None = None,
) -> Plan:
    """A CWB plan: the measured rows' bins, plus what the solve needs in ``plan.data``.

    ``measurable`` restricts the measured rows to the bins a rig reaches
    (``core.acquisition.arm_angles.reach``; analyse tables zeroed outside it). The solve then covers
    those bins (``data["reach_bins"]``) and pull-push extrapolates them into the rest; ``score``
    (:func:`core.reconstruction.cwb.residual_energy`) places them where the corpus says a box is
    best read off one bin; without it, at box centres (:func:`select_rows`). ``prior``
    (:func:`core.reconstruction.cwb.residual_mean`, shape ``grid.shape``, analysis domain, per unit
    table norm) is stored for the solve: what it assumes outside the CWB instead of 0.
    """
    rows = select_rows(cwb, measurable=measurable, score=score)
    n = cwb.n
    indices = np.union1d([0], cwb.indices)
    meas = rows.pos[rows.measured]
    bins = cwb.grid.flat_index(meas[:, 0], meas[:, 1], meas[:, 2])
    data = {
        "cwb_indices": indices,
        "cube_side": np.asarray([n]),
        "row_level": rows.level,
        "row_pos": rows.pos,
        "row_measured": rows.measured,
    }
    if measurable is not None:  # what the solve reconstructs; the rest has no value
        reach = np.asarray(measurable, dtype=bool) & cwb.grid.valid
        data["reach_bins"] = np.flatnonzero(reach).astype(np.int32)
    if prior is not None:
        prior = np.asarray(prior, dtype=np.float32)
        if prior.shape != cwb.grid.shape or not np.all(np.isfinite(prior)):
            raise ConfigError(f"the CWB prior must be finite, of shape {cwb.grid.shape}")
        data["prior"] = np.where(cwb.grid.valid, prior, np.float32(0.0))
    info = {
        "cwb_size": int(indices.size),
        "free_rows": int((~rows.measured).sum()),
        "domain": cwb.domain,
        "wavelet": cwb.wavelet,
        "precision": cwb.precision,
        "positions": "centre" if score is None else "score",
        "prior": prior is not None,
        "level_sizes": {str(k): v for k, v in cwb.level_sizes().items()},
        **(meta or {}),
    }
    return Plan(name, "cwb", cwb.grid, bins, data=data, meta=info)


def _plan_parts(plan: Plan) -> tuple[CwbRows, np.ndarray, int, str]:
    try:
        rows = CwbRows(plan.data["row_level"], plan.data["row_pos"], plan.data["row_measured"])
        return rows, plan.data["cwb_indices"], int(plan.data["cube_side"][0]), plan.meta["domain"]
    except KeyError as err:
        raise ConfigError(
            f"plan {plan.name} is a {plan.method} plan, not a CWB plan (no {err.args[0]})"
        ) from None


def collapse_low_levels(
    mapped: np.ndarray, rows: CwbRows, n: int, grid: Grid, *, side: int = 16
) -> np.ndarray:
    """Coarse coefficients (indices < ``side/2`` per axis) from a ``side``³ collapse.

    Each cell of the collapsed grid gets the mean of the samples in it, times the
    fraction of its bins that are valid (the rest are 0 in the analysis domain).
    Empty cells take the mean of all samples. Returns the (side/2)³ corner of the
    full cube's coefficients (levels 0–2 for side 16).
    """
    levels = max_levels(n)
    cell = n // side
    meas = rows.pos[rows.measured & (rows.level == levels)]
    c = meas // cell
    flat = np.ravel_multi_index(tuple(c.T), (side,) * 3)
    sums = np.bincount(flat, weights=mapped, minlength=side**3)
    counts = np.bincount(flat, minlength=side**3)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(counts > 0, sums / counts, mapped.mean() if mapped.size else 0.0)
    cube = _valid_cube(grid, n)
    frac = cube.reshape(side, cell, side, cell, side, cell).mean(axis=(1, 3, 5))
    coarse = haar3((means.reshape((side,) * 3) * frac).astype(np.float32))
    h = side // 2
    return coarse[:h, :h, :h] * float(cell) ** 1.5


_FILL_CHUNK = 1 << 14


def fill_missing(measured: TabulatedBrdf, voxels: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Values at ``voxels``, a missing one (not finite) estimated from the measured bins.

    A missing value is interpolated linearly along φd (periodic, as the grid folds it) between the
    nearest measured bins of its (θh, θd) row, in that channel; where the row has no measured bin,
    pull-push (:func:`core.reconstruction.reconstruct.pullpush_method`) of every measured bin gives
    it. Measured values are returned unchanged.

    Parameters
    ----------
    measured : TabulatedBrdf
        Values where measured, NaN elsewhere; every channel must have some.
    voxels : ndarray of int, shape (m, 3)
        Bin index triples (θh, θd, φd), valid bins of ``measured.grid``.

    Returns
    -------
    values : ndarray, shape (3, m)
    missing : ndarray of bool, shape (3, m)
        Which of them were estimated.
    pulled : int
        How many voxels (in any channel) had no measured bin in their row: pull-push's.

    Raises
    ------
    ConfigError
        A channel has no measured bin at all.
    """
    grid = measured.grid
    have = np.isfinite(measured.values) & grid.valid
    if empty := [name for c, name in enumerate("RGB") if not have[c].any()]:
        raise ConfigError(
            f"nothing measured in channel {', '.join(empty)}: the cwb solve needs some"
        )
    i, j, k = (np.asarray(voxels, dtype=np.intp).reshape(-1, 3)).T
    values = measured.values[:, i, j, k].copy()
    missing = ~np.isfinite(values)
    c, q = np.nonzero(missing)
    if c.size == 0:
        return values, missing, 0
    n = grid.n_pd
    at = np.arange(n)
    found = np.zeros(c.size, dtype=bool)
    for s in range(0, c.size, _FILL_CHUNK):  # (chunk, n_pd) arrays: memory stays bounded
        cs, qs = c[s : s + _FILL_CHUNK], q[s : s + _FILL_CHUNK]
        ii, jj, kk = i[qs], j[qs], k[qs]
        row = have[cs, ii, jj]  # the measured bins of each missing value's (θh, θd) row
        ahead = np.where(row, (at[None, :] - kk[:, None]) % n, n + 1)
        behind = np.where(row, (kk[:, None] - at[None, :]) % n, n + 1)
        right, left = np.argmin(ahead, axis=1), np.argmin(behind, axis=1)
        dr = np.take_along_axis(ahead, right[:, None], axis=1)[:, 0].astype(float)
        dl = np.take_along_axis(behind, left[:, None], axis=1)[:, 0].astype(float)
        ok = row.any(axis=1)
        v = measured.values
        est = (v[cs, ii, jj, left] * dr + v[cs, ii, jj, right] * dl) / np.maximum(dl + dr, 1.0)
        values[cs[ok], qs[ok]] = est[ok]
        found[s : s + _FILL_CHUNK] = ok
    pulled = 0
    if not found.all():
        pp = pullpush_method(measured).values
        cc, qq = c[~found], q[~found]
        values[cc, qq] = pp[cc, i[qq], j[qq], k[qq]]
        pulled = int(np.unique(qq).size)
    return values, missing, pulled


def _inverse(coeffs: np.ndarray, indices: np.ndarray, n: int) -> np.ndarray:
    """The (n, n, n) table of CWB coefficients ``coeffs`` at flat ``indices`` (0 elsewhere)."""
    cube = np.zeros(n**3, dtype=np.float32)
    cube[indices] = coeffs
    return ihaar3(cube.reshape((n,) * 3))


@method("cwb")
def cwb_method(
    measured: TabulatedBrdf,
    *,
    plan: Plan | None = None,
    low_levels: str = "solve",
    outside: str = "prior",
    prior_weight: float = 0.5,
    **_: Any,
) -> TabulatedBrdf:
    """Reconstruct from a CWB plan's measured bins by the sparse solve (module notes).

    Parameters
    ----------
    measured : TabulatedBrdf
        Values at the plan's bins (all channels); NaN elsewhere. A plan bin without a value
        is estimated from the measured bins (:func:`fill_missing`; module notes);
        ``meta["missing_bins"]`` of the result counts them, of ``meta["plan_bins"]``.
    plan : Plan, keyword-only
        A plan from :func:`build_plan`.
    low_levels : {"solve", "collapse"}, keyword-only
        Take levels 0–2 from the solve, or from a 16³ collapse of the samples (the paper).
    outside : {"prior", "zero"}, keyword-only
        What the coefficients outside the CWB are taken to be. ``prior``: the plan's corpus
        prior (``plan.data["prior"]``, :func:`core.reconstruction.cwb.residual_mean`) scaled by each
        channel's norm from a first solve; plans without one fall back to ``zero``, the
        paper's choice.
    prior_weight : float, keyword-only
        Shrinks the prior toward 0. On the shared MERL set's 3 % plan, 0.5 lowers the median
        relative RMS from 1.35 % to 1.21 % (1.0: 1.12 %) but raises the cosine-weighted RMS
        from 3.50 % to 3.75 % (1.0: 5.70 %) and the log-RMSE (docs/reconstruction.md).
    """
    if plan is None:
        raise ConfigError("the cwb method needs its plan (--plan)")
    _check_options(low_levels, outside, prior_weight)
    rows, indices, n, domain = _plan_parts(plan)
    if low_levels == "collapse" and n < 16:
        raise ConfigError(f"low_levels collapse reads a 16³ collapse; this grid's cube is {n}³")
    grid = measured.grid
    if grid != plan.grid:
        raise ConfigError(f"plan {plan.name} is on a {plan.grid} grid, the data on {grid}")
    meas = rows.pos[rows.measured]
    # A missing plan bin is an unknown: its equation takes the prior's estimate of it.
    at, missing, pulled = fill_missing(measured, meas)
    table = np.zeros((3, *grid.shape))
    table[:, meas[:, 0], meas[:, 1], meas[:, 2]] = at
    mapped = to_domain(table, grid, domain)[:, meas[:, 0], meas[:, 1], meas[:, 2]]
    H = design_matrix(rows, indices, n).tocsc()
    lu = spla.splu(H)
    out = np.empty((3, *grid.shape))
    rhs = np.zeros(rows.level.size)
    low = np.flatnonzero(np.max(np.unravel_index(indices, (n, n, n)), axis=0) < 8)
    prior = plan.data.get("prior") if outside == "prior" else None
    if prior is not None:
        # The samples minus the prior's share of them: what the CWB part must explain.
        rhs[rows.measured] = prior[meas[:, 0], meas[:, 1], meas[:, 2]]
        prior_coeffs = lu.solve(rhs)
    for c in range(3):
        rhs[:] = 0.0
        rhs[rows.measured] = mapped[c]
        coeffs = lu.solve(rhs)
        scale = 0.0
        if prior is not None:
            # The prior is per unit norm; the first solve gives this channel's norm.
            first = _inverse(coeffs, indices, n)[: grid.n_th, : grid.n_td, : grid.n_pd]
            scale = float(np.sqrt(np.sum(first[grid.valid].astype(np.float64) ** 2)))
            scale *= prior_weight
            coeffs = coeffs - scale * prior_coeffs
        if low_levels == "collapse":
            coarse = collapse_low_levels(mapped[c], rows, n, grid)
            li, lj, lk = np.unravel_index(indices[low], (n, n, n))
            coeffs[low] = coarse[li, lj, lk]
        out[c] = _inverse(coeffs, indices, n)[: grid.n_th, : grid.n_td, : grid.n_pd]
        if prior is not None:
            out[c] += scale * prior
    values = from_domain(out, grid, domain)
    if domain == "linear":
        values = np.maximum(values, 0.0)  # ringing below zero is not a reflectance
    meta = {
        "low_levels": low_levels,
        "outside": "prior" if prior is not None else "zero",
        "plan_bins": int(meas.shape[0]),
        "missing_bins": int(missing.any(axis=0).sum()),
    }
    if meta["missing_bins"]:
        meta["missing_fill"] = "phi_d interpolation" + (
            f", pull-push for {pulled:,}" if pulled else ""
        )
    if prior is not None:
        meta["prior_weight"] = prior_weight
    if "reach_bins" in plan.data:
        values = _beyond_reach(values, plan, meta)
    return TabulatedBrdf(values, name=measured.name, meta=meta)


def _check_options(low_levels: str, outside: str, prior_weight: float) -> None:
    if low_levels not in ("solve", "collapse"):
        raise ConfigError(f"low_levels must be solve or collapse, got {low_levels!r}")
    if outside not in ("prior", "zero"):
        raise ConfigError(f"outside must be prior or zero, got {outside!r}")
    if not 0.0 <= prior_weight <= 1.0:
        raise ConfigError(f"prior_weight must be in [0, 1], got {prior_weight}")


def _beyond_reach(values: np.ndarray, plan: Plan, meta: dict[str, Any]) -> np.ndarray:
    """The solved table made whole beyond the rig's reach (noted in ``meta``).

    The analysis saw 0 beyond the reach, so the solve says nothing there: pull-push extrapolates
    the solved bins into the rest.
    """
    grid = plan.grid
    inside = np.zeros(grid.size, dtype=bool)
    inside[np.asarray(plan.data["reach_bins"], dtype=np.int64)] = True
    inside = inside.reshape(grid.shape)
    solved = TabulatedBrdf(np.where(inside, values, np.nan))
    meta.update(reach_bins=int(inside.sum()), beyond_reach="pull-push of the solved bins")
    return np.where(inside, values, pullpush_method(solved).values)
