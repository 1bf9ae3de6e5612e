"""Which arm angles to measure: predicted coverage, greedy set cover, travel order, scan time.

From the (calibrated) bench, every candidate arm angle on a grid (default every 0.5° within
the turntable's soft limits) is simulated: the sphere's pixels on the HDR grid are mapped to
bins exactly as the scan will map them (:func:`core.acquisition.binning.map_pixels`, the same masks:
grazing light or view, the light's housing in front of the lens). That gives a sparse
``angles × bins`` matrix of expected sample counts. The planner then picks angles greedily —
each time the one that adds the most still-needed samples, a bin needing
``min(min_samples, what all candidates together can give)`` — until nothing more can be
gained (the classical ln n-approximate greedy set multicover) — or, with ``min_gain``, until
the best remaining angle would add fewer than that many bin-samples: the last angles of a
greedy cover each top up a handful of bins, so a small stop saves scan time for a few
bins left short of ``min_samples`` (:attr:`ScanSchedule.short`). The chosen angles are sorted
into one monotonic sweep starting from the end nearest the arm's current position.

Bins the candidates never see are *unreachable* (e.g. large θd needs the light behind the
sphere, beyond the soft limits; θd near 0 needs the light in front of the camera); bins seen
fewer than ``min_samples`` times in total are *under-sampled*. :func:`reach` is the set of
bins a rig measures well, for plans made to be measured on it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse

from core.acquisition.bench import Bench
from core.acquisition.binning import BinningOptions, SphereGeometry, map_pixels
from core.acquisition.hdr import binned_camera
from core.errors import ConfigError
from core.grid import Grid
from core.plans import Plan, dense


@dataclass(frozen=True)
class Timing:
    """What one arm angle costs besides the move: settle, bracket, per-frame overhead.

    Attributes
    ----------
    speed_deg_s : float
        Arm speed.
    settle_s : float
        Acceleration, deceleration and settling per move.
    exposures_s : tuple of float
        The bracket.
    frame_overhead_s : float
        Readout and transfer per frame.
    processing_s : float
        HDR merge, EXR, binning per angle.
    """

    speed_deg_s: float = 20.0
    settle_s: float = 0.5
    exposures_s: tuple[float, ...] = (0.001, 0.004, 0.016, 0.064, 0.25)
    frame_overhead_s: float = 0.3
    processing_s: float = 0.3

    def per_angle_s(self) -> float:
        return (
            self.settle_s
            + sum(self.exposures_s)
            + len(self.exposures_s) * self.frame_overhead_s
            + self.processing_s
        )


@dataclass(frozen=True)
class ScanSchedule:
    """The planner's answer.

    Attributes
    ----------
    angles_deg : ndarray, shape (k,)
        Arm angles in scan order (one monotonic sweep).
    expected : ndarray, shape (n,), int
        Expected samples per plan bin from the chosen angles (order of ``bins``).
    bins : ndarray, shape (n,), int64
        The plan's bins (unique, sorted).
    unreachable : ndarray of int64
        Plan bins no candidate angle sees.
    undersampled : ndarray of int64
        Plan bins seen, but fewer than ``min_samples`` times by all candidates together.
    min_samples : int
    short : ndarray of int64
        Plan bins the chosen angles give fewer samples than they could (fewer than
        ``min(min_samples, all candidates' total)``): left short by the ``min_gain`` stop.
    min_gain : int
    travel_deg : float
        Arm travel from ``start_deg`` through the sweep.
    estimated_s : float
        Moves plus per-angle costs (:class:`Timing`).
    """

    angles_deg: np.ndarray
    expected: np.ndarray
    bins: np.ndarray
    unreachable: np.ndarray
    undersampled: np.ndarray
    min_samples: int
    travel_deg: float
    estimated_s: float
    short: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    min_gain: int = 1

    def summary(self) -> dict:
        return {
            "angles": len(self.angles_deg),
            "plan_bins": int(self.bins.size),
            "covered": int(np.sum(self.expected >= self.min_samples)),
            "undersampled": int(self.undersampled.size),
            "unreachable": int(self.unreachable.size),
            "short": int(self.short.size),
            "min_samples": self.min_samples,
            "min_gain": self.min_gain,
            "travel_deg": round(self.travel_deg, 1),
            "estimated_s": round(self.estimated_s, 1),
        }


def candidate_angles(low: float, high: float, *, step_deg: float = 0.5) -> np.ndarray:
    """Arm angles from ``low`` to ``high`` (inclusive where it falls on the step)."""
    if not (high >= low and step_deg > 0):
        raise ConfigError(
            f"candidate angles need low <= high and a positive step, got {low}, {high}"
        )
    n = int(np.floor((high - low) / step_deg + 1e-9)) + 1
    return low + step_deg * np.arange(n)


def coverage(
    bench: Bench,
    plan: Plan,
    angles_deg: Sequence[float],
    *,
    options: BinningOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[sparse.csr_matrix, np.ndarray]:
    """Expected samples of each plan bin at each angle.

    Parameters
    ----------
    bench : Bench
        Full-resolution geometry; the HDR images' binned grid is used.
    plan : Plan
    angles_deg : sequence of float
    options : BinningOptions, keyword-only
    progress : callable(done, total), keyword-only
        Called after each angle; an exception it raises (an abort) ends the work there.

    Returns
    -------
    counts : scipy.sparse.csr_matrix, shape (len(angles), n)
        Sample counts (int32).
    bins : ndarray, shape (n,), int64
        The plan's bins, column order of ``counts``.
    """
    bins = np.unique(plan.bins)
    column = np.full(plan.grid.size, -1, dtype=np.int64)
    column[bins] = np.arange(bins.size)
    geo = SphereGeometry(
        Bench(binned_camera(bench.camera), bench.sphere, bench.arm), options=options
    )
    rows, cols, vals = [], [], []
    for i, a in enumerate(angles_deg):
        mapped = map_pixels(geo, bench.arm.light_position(float(a)), plan.grid)
        c = column[mapped.bins]
        c = c[c >= 0]
        if c.size:
            u, n = np.unique(c, return_counts=True)
            rows.append(np.full(u.size, i))
            cols.append(u)
            vals.append(n)
        if progress is not None:
            progress(i + 1, len(angles_deg))
    if not rows:
        return sparse.csr_matrix((len(angles_deg), bins.size), dtype=np.int32), bins
    m = sparse.csr_matrix(
        (np.concatenate(vals).astype(np.int32), (np.concatenate(rows), np.concatenate(cols))),
        shape=(len(angles_deg), bins.size),
    )
    return m, bins


def greedy_cover(counts: sparse.csr_matrix, need: np.ndarray, *, min_gain: int = 1) -> list[int]:
    """Rows of ``counts`` that together give every column ``need`` samples (greedy).

    Each step takes the row with the largest gain ``Σ min(still_needed, count)`` (the
    bin-samples it still contributes); stops when nothing more is needed or the best row
    would add fewer than ``min_gain`` bin-samples (1: until no row adds anything). Ties go
    to the lower row.
    """
    if min_gain < 1:
        raise ConfigError(f"min_gain must be at least 1, got {min_gain}")
    need = np.asarray(need, dtype=np.int64).copy()
    counts = counts.tocsr()
    chosen: list[int] = []
    taken = np.zeros(counts.shape[0], dtype=bool)
    starts = counts.indptr[:-1]
    nonempty = np.diff(counts.indptr) > 0
    while need.any():
        gain_each = np.minimum(need[counts.indices], counts.data)
        gains = np.zeros(counts.shape[0], dtype=np.int64)
        if nonempty.any():
            gains[nonempty] = np.add.reduceat(gain_each, starts[nonempty])
        gains[taken] = 0
        best = int(np.argmax(gains))
        if gains[best] <= 0 or gains[best] < min_gain:
            break
        chosen.append(best)
        taken[best] = True
        row = slice(counts.indptr[best], counts.indptr[best + 1])
        cols = counts.indices[row]
        need[cols] = np.maximum(need[cols] - counts.data[row], 0)
    return chosen


def plan_scan(
    bench: Bench,
    plan: Plan,
    *,
    limits_deg: tuple[float, float] = (-170.0, 170.0),
    step_deg: float = 0.5,
    min_samples: int = 4,
    min_gain: int = 1,
    start_deg: float = 0.0,
    timing: Timing | None = None,
    options: BinningOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ScanSchedule:
    """The fewest arm angles (greedy) that give each plan bin ``min_samples`` samples.

    Parameters
    ----------
    bench : Bench
        Full-resolution geometry (calibrated where possible).
    plan : Plan
    limits_deg : (float, float), keyword-only
        The turntable's soft limits.
    step_deg : float, keyword-only
        Spacing of the candidate angles.
    min_samples : int, keyword-only
        Samples wanted per bin (4 is the least from which the 25 % trim drops anything).
    min_gain : int, keyword-only
        Stop adding arm angles once the best next one would add fewer than this many
        still-needed bin-samples (``Σ min(still_needed, count)`` over the plan's bins); the
        bins left below their target are :attr:`ScanSchedule.short`. 1 (the default) runs
        the cover to the end.
    start_deg : float, keyword-only
        Where the arm is now; the sweep starts at the nearer end.
    timing : Timing, keyword-only
    options : BinningOptions, keyword-only
        Must match the scan's.
    progress : callable(done, total), keyword-only
        Called after each candidate angle is mapped (most of the work); an exception it
        raises (an abort) ends the planning there.

    Returns
    -------
    ScanSchedule
    """
    if min_samples < 1:
        raise ConfigError(f"min_samples must be at least 1, got {min_samples}")
    timing = timing or Timing()
    cands = candidate_angles(*limits_deg, step_deg=step_deg)
    counts, bins = coverage(bench, plan, cands, options=options, progress=progress)
    total = np.asarray(counts.sum(axis=0)).ravel()
    need = np.minimum(total, min_samples)
    chosen = sorted(greedy_cover(counts, need, min_gain=min_gain))
    return _schedule(
        cands[chosen],
        counts[chosen],
        bins,
        total,
        min_samples=min_samples,
        min_gain=min_gain,
        start_deg=start_deg,
        timing=timing,
    )


def schedule_angles(
    bench: Bench,
    plan: Plan,
    angles_deg: Sequence[float],
    *,
    min_samples: int = 4,
    start_deg: float = 0.0,
    timing: Timing | None = None,
    options: BinningOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ScanSchedule:
    """The schedule of arm angles chosen beforehand (a photo plan's): the same sweep order,
    expected samples and time as :func:`plan_scan` gives its own choice.

    Parameters
    ----------
    bench : Bench
    plan : Plan
        The bins the angles are meant to see (their expected samples are reported).
    angles_deg : sequence of float
        The arm angles, any order; duplicates are measured once.
    min_samples, start_deg, timing, options, progress : keyword-only
        As :func:`plan_scan`.
    """
    angles = np.unique(np.asarray(angles_deg, dtype=np.float64))
    if angles.size == 0:
        raise ConfigError(f"plan {plan.name} names no arm angle")
    counts, bins = coverage(bench, plan, angles, options=options, progress=progress)
    total = np.asarray(counts.sum(axis=0)).ravel()
    return _schedule(
        angles,
        counts,
        bins,
        total,
        min_samples=min_samples,
        min_gain=1,
        start_deg=start_deg,
        timing=timing or Timing(),
    )


def _schedule(
    angles: np.ndarray,
    counts: sparse.csr_matrix,
    bins: np.ndarray,
    total: np.ndarray,
    *,
    min_samples: int,
    min_gain: int,
    start_deg: float,
    timing: Timing,
) -> ScanSchedule:
    """Chosen ``angles`` (ascending; ``counts`` their rows) as one sweep from ``start_deg``.

    ``total`` is what every candidate together gives each bin (for the reach of the plan).
    """
    if angles.size and abs(angles[-1] - start_deg) < abs(angles[0] - start_deg):
        angles = angles[::-1]
    expected = np.asarray(counts.sum(axis=0)).ravel().astype(np.int64)
    need = np.minimum(total, min_samples)
    moves = np.abs(np.diff(np.r_[start_deg, angles]))
    estimated = float(np.sum(moves / timing.speed_deg_s) + angles.size * timing.per_angle_s())
    return ScanSchedule(
        angles_deg=angles,
        expected=expected,
        bins=bins,
        unreachable=bins[total == 0],
        undersampled=bins[(total > 0) & (total < min_samples)],
        min_samples=int(min_samples),
        travel_deg=float(moves.sum()),
        estimated_s=estimated,
        short=bins[expected < need],
        min_gain=int(min_gain),
    )


def reach(
    bench: Bench,
    grid: Grid,
    *,
    min_samples: int = 4,
    limits_deg: tuple[float, float] = (-170.0, 170.0),
    step_deg: float = 0.5,
    options: BinningOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> np.ndarray:
    """The bins a rig measures well: where a plan made for it should put its bins.

    A bin is in reach when every candidate arm angle together gives it at least
    ``min_samples`` samples (so a scan planned with that ``min_samples`` covers it) and its
    upper θd edge lies within the binning's grazing limit acos(``min_cos``): above that only
    part of the bin is observable, and the mean of its samples is that part's, not the bin's.

    Parameters
    ----------
    bench : Bench
        The rig's geometry (nominal or calibrated).
    grid : Grid
    min_samples, limits_deg, step_deg, options, progress : keyword-only
        As :func:`plan_scan`.

    Returns
    -------
    ndarray of bool, shape ``grid.shape``; only valid bins are True.
    """
    if min_samples < 1:
        raise ConfigError(f"min_samples must be at least 1, got {min_samples}")
    options = options or BinningOptions()
    cands = candidate_angles(*limits_deg, step_deg=step_deg)
    counts, bins = coverage(bench, dense(grid), cands, options=options, progress=progress)
    total = np.asarray(counts.sum(axis=0)).ravel()
    seen = np.zeros(grid.size, dtype=bool)
    seen[bins[total >= min_samples]] = True
    inside = grid.theta_d_below(math.degrees(math.acos(options.min_cos)))
    return seen.reshape(grid.shape) & inside[None, :, None] & grid.valid
