"""A photo plan (``photos-K``): K arm angles, the bins each photo sees, and what it predicts.

It is a :class:`core.plans.Plan` (an ``.npz`` of plain arrays, no pickle) with
``meta["kind"] == "photos"`` and ``method`` the reconstruction it was chosen for
(``footprint-fit``). Its ``bins`` are the union of the bins the photos see (every channel), so
a bin-plan reader — the scan planner's set cover, ``plan show`` of an older brdflab — still
finds a plan it understands. The photos themselves are in ``data``:

- ``arm_angles_deg`` float64 (K,): the arm angles, ascending (a scan takes them as they are,
  in one sweep);
- ``photo_indptr`` int64 (K+1,), ``photo_bins`` int64 (nnz,), ``photo_counts`` int32 (nnz,):
  CSR rows, photo k's bins ``photo_bins[indptr[k]:indptr[k+1]]`` and the samples its pixels
  give each (the rig's nominal geometry, the binning's masks);
- ``footprint_theta_d`` int64 (K,): the θd index of the bins at photo k's mirror point, whose
  footprint mean it measures (−1 where the mirror point is not seen).

``meta`` records the rig (name, identity: a hash of its geometry, turntable limits, the
binning's grazing limit), the corpus (folder, identity, materials), the footprint
(``footprint_theta_h_deg``, ``footprint_bins``, ``sphere_px``), ``min_samples``, the selection
(``selection``: how, candidates, leave-one-out materials, score) and the predicted error
(``predicted``: the three metrics and the relative RMS below the grazing limit, median and mean
over the corpus, each material left out of the fit).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse

from core.acquisition import arm_angles
from core.acquisition.bench import Bench
from core.acquisition.binning import BinningOptions
from core.acquisition.session import bench_to_dict
from core.errors import ConfigError, FormatError
from core.grid import Grid
from core.plans import Plan, dense
from core.reconstruction.footprint_fit import NAME as METHOD
from core.reconstruction.footprint_fit import footprint_bins

KIND = "photos"


def is_photo_plan(plan: Plan) -> bool:
    """Whether a plan is a photo plan (its ``meta["kind"]``)."""
    return plan.meta.get("kind") == KIND


def rig_identity(bench: Bench, limits_deg: tuple[float, float], options: BinningOptions) -> str:
    """A short hash of what a photo plan depends on: the geometry, the limits, the binning."""
    blob = json.dumps(
        {
            "bench": bench_to_dict(bench),
            "limits": [float(limits_deg[0]), float(limits_deg[1])],
            "min_cos": options.min_cos,
            "light_radius_mm": options.light_radius_mm,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass
class Coverage:
    """What each candidate arm angle's photo sees.

    Attributes
    ----------
    grid : Grid
    angles_deg : ndarray (n,)
    counts : scipy.sparse.csr_matrix (n, n_valid), int32
        Expected samples per valid bin (columns: ``np.flatnonzero(grid.valid)``).
    footprint_theta_d : ndarray of int64 (n,)
        θd index of each photo's mirror point (−1: not seen).
    """

    grid: Grid
    angles_deg: np.ndarray
    counts: sparse.csr_matrix
    footprint_theta_d: np.ndarray

    def __len__(self) -> int:
        return int(self.angles_deg.size)

    @property
    def valid(self) -> np.ndarray:
        return np.flatnonzero(self.grid.valid.ravel())

    def take(self, rows: Sequence[int]) -> Coverage:
        rows = np.asarray(rows, dtype=np.intp)
        return Coverage(
            self.grid, self.angles_deg[rows], self.counts[rows], self.footprint_theta_d[rows]
        )


def mirror_theta_d(counts: sparse.csr_matrix, grid: Grid, theta_fp: float) -> np.ndarray:
    """Per photo, the θd index of its bins nearest the mirror point, or −1.

    The pixels within a pixel of the mirror point see it: θh below twice the footprint, which
    the sphere's curvature stretches by 1/cos θo towards the outline (cos θo = cos θd at the
    mirror point), and at least the first θh bin. Their most sampled θd index is the
    footprint's. A photo without such pixels (the light's housing in front of the mirror point,
    a grazing phase angle) has none.
    """
    valid = np.flatnonzero(grid.valid.ravel())
    i_th, i_td, _ = grid.unravel(valid)
    td_centre = (np.arange(grid.n_td) + 0.5) * (math.pi / 2) / grid.n_td
    out = np.full(counts.shape[0], -1, dtype=np.int64)
    counts = counts.tocsr()
    for k in range(counts.shape[0]):
        cols = counts.indices[counts.indptr[k] : counts.indptr[k + 1]]
        n = counts.data[counts.indptr[k] : counts.indptr[k + 1]]
        if not cols.size:
            continue
        td = float(np.average(td_centre[i_td[cols]], weights=n))
        near = max(1, footprint_bins(grid, 2.0 * theta_fp / max(math.cos(td), 0.2)))
        close = i_th[cols] < near
        if close.any():
            per = np.bincount(i_td[cols[close]], weights=n[close], minlength=grid.n_td)
            out[k] = int(np.argmax(per))
    return out


def coverage(
    bench: Bench,
    grid: Grid,
    angles_deg: Sequence[float],
    *,
    theta_fp: float,
    options: BinningOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Coverage:
    """:func:`core.acquisition.arm_angles.coverage` of every valid bin, and the footprints."""
    angles = np.asarray(angles_deg, dtype=np.float64)
    counts, bins = arm_angles.coverage(
        bench, dense(grid), angles, options=options, progress=progress
    )
    valid = np.flatnonzero(grid.valid.ravel())
    if not np.array_equal(bins, valid):  # the dense plan's bins are the valid ones, sorted
        raise RuntimeError("coverage columns are not the grid's valid bins")
    # Beyond the grazing limit only part of a bin is observable, and the mean of its samples
    # is that part's, not the bin's (as core.acquisition.arm_angles.reach): not seen.
    options = options or BinningOptions()
    inside = grid.theta_d_below(math.degrees(math.acos(options.min_cos)))
    keep = inside[grid.unravel(valid)[1]]
    counts = counts.tocsr().astype(np.int32)
    counts.data[~keep[counts.indices]] = 0
    counts.eliminate_zeros()
    fp = mirror_theta_d(counts, grid, theta_fp)
    fp[(fp >= 0) & ~inside[np.maximum(fp, 0)]] = -1
    return Coverage(grid, angles, counts, fp)


@dataclass
class PhotoPlan:
    """A photo plan in memory; :meth:`to_plan` / :meth:`from_plan` convert to the file's Plan.

    Attributes
    ----------
    name : str
    grid : Grid
    angles_deg : ndarray (K,)
    indptr, bins, counts : ndarray
        CSR of the photos' flat bin indices and sample counts.
    footprint_theta_d : ndarray of int64 (K,)
    method : str
    meta : dict
    """

    name: str
    grid: Grid
    angles_deg: np.ndarray
    indptr: np.ndarray
    bins: np.ndarray
    counts: np.ndarray
    footprint_theta_d: np.ndarray
    method: str = METHOD
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.angles_deg = np.asarray(self.angles_deg, dtype=np.float64).reshape(-1)
        self.indptr = np.asarray(self.indptr, dtype=np.int64).reshape(-1)
        self.bins = np.asarray(self.bins, dtype=np.int64).reshape(-1)
        self.counts = np.asarray(self.counts, dtype=np.int32).reshape(-1)
        self.footprint_theta_d = np.asarray(self.footprint_theta_d, dtype=np.int64).reshape(-1)
        k = self.angles_deg.size
        problems = []
        if not np.all(np.isfinite(self.angles_deg)):
            problems.append("arm angles must be finite")
        if self.indptr.size != k + 1 or self.indptr[0] != 0 or np.any(np.diff(self.indptr) < 0):
            problems.append(f"photo_indptr must be {k + 1} non-decreasing offsets from 0")
        elif self.indptr[-1] != self.bins.size:
            problems.append("photo_indptr does not end at the number of photo bins")
        if self.bins.shape != self.counts.shape:
            problems.append("photo_bins and photo_counts differ in length")
        if self.bins.size and (self.bins.min() < 0 or self.bins.max() >= self.grid.size):
            problems.append(f"a photo bin lies outside the {self.grid} grid")
        if self.counts.size and self.counts.min() < 1:
            problems.append("photo counts must be ≥ 1")
        if self.footprint_theta_d.size != k or np.any(
            (self.footprint_theta_d < -1) | (self.footprint_theta_d >= self.grid.n_td)
        ):
            problems.append(f"footprint_theta_d must hold {k} θd indices (or -1)")
        if problems:
            raise ValueError(f"photo plan {self.name}: " + "; ".join(problems))

    @property
    def k(self) -> int:
        return int(self.angles_deg.size)

    def photo(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Photo i's flat bins and sample counts."""
        sl = slice(self.indptr[i], self.indptr[i + 1])
        return self.bins[sl], self.counts[sl]

    def total_counts(self) -> np.ndarray:
        """Samples per bin from all photos, (grid.size,) int64."""
        return np.bincount(self.bins, weights=self.counts, minlength=self.grid.size).astype(
            np.int64
        )

    def footprint_theta_h(self) -> float:
        """The footprint (radians) the plan was made with."""
        return math.radians(float(self.meta.get("footprint_theta_h_deg", 0.0)))

    def seen(self, min_samples: int | None = None) -> np.ndarray:
        """The bins all photos together give at least ``min_samples`` samples (flat, sorted)."""
        n = self.total_counts()
        least = int(self.meta.get("min_samples", 1) if min_samples is None else min_samples)
        return np.flatnonzero(n >= max(least, 1))

    def to_plan(self) -> Plan:
        meta = {
            **self.meta,
            "kind": KIND,
            "photos": self.k,
            "arm_angles_deg": [round(float(a), 4) for a in self.angles_deg],
        }
        return Plan(
            self.name,
            self.method,
            self.grid,
            self.seen(),
            data={
                "arm_angles_deg": self.angles_deg,
                "photo_indptr": self.indptr,
                "photo_bins": self.bins,
                "photo_counts": self.counts,
                "footprint_theta_d": self.footprint_theta_d,
            },
            meta=meta,
        )

    @classmethod
    def from_plan(cls, plan: Plan) -> PhotoPlan:
        """The photo plan a Plan holds; FormatError when it is not one or is inconsistent."""
        if not is_photo_plan(plan):
            raise FormatError(f"plan {plan.name} is a {plan.method} plan, not a photo plan")
        need = ("arm_angles_deg", "photo_indptr", "photo_bins", "photo_counts")
        if missing := [k for k in need if k not in plan.data]:
            raise FormatError(f"photo plan {plan.name}: missing {', '.join(missing)}")
        k = np.asarray(plan.data["arm_angles_deg"]).size
        fp = plan.data.get("footprint_theta_d", np.full(k, -1))
        try:
            return cls(
                plan.name,
                plan.grid,
                plan.data["arm_angles_deg"],
                plan.data["photo_indptr"],
                plan.data["photo_bins"],
                plan.data["photo_counts"],
                fp,
                method=plan.method,
                meta={key: v for key, v in plan.meta.items() if key not in ("kind", "photos")},
            )
        except (TypeError, ValueError) as err:
            raise FormatError(str(err)) from None

    @classmethod
    def from_coverage(
        cls, name: str, cov: Coverage, rows: Sequence[int], *, meta: dict | None = None
    ) -> PhotoPlan:
        """The plan of coverage rows ``rows`` (sorted by arm angle)."""
        rows = np.asarray(rows, dtype=np.intp)
        rows = rows[np.argsort(cov.angles_deg[rows], kind="stable")]
        sub = cov.counts[rows].tocsr()
        sub.sort_indices()
        valid = cov.valid
        return cls(
            name,
            cov.grid,
            cov.angles_deg[rows],
            sub.indptr,
            valid[sub.indices],
            sub.data,
            cov.footprint_theta_d[rows],
            meta=dict(meta or {}),
        )

    def summary(self) -> dict:
        """JSON-able facts for ``plan show``: angles, bins per photo, footprint, prediction."""
        _, i_td, _ = self.grid.unravel(self.bins)
        per = []
        for i in range(self.k):
            sl = slice(self.indptr[i], self.indptr[i + 1])
            td = i_td[sl]
            per.append(
                {
                    "arm_angle_deg": float(self.angles_deg[i]),
                    "bins": int(sl.stop - sl.start),
                    "samples": int(self.counts[sl].sum()),
                    "theta_d_deg": [
                        round(float(td.min()) * 90.0 / self.grid.n_td, 1) if td.size else None,
                        round(float(td.max() + 1) * 90.0 / self.grid.n_td, 1) if td.size else None,
                    ],
                    "footprint_theta_d": int(self.footprint_theta_d[i]),
                }
            )
        return {"photos": per, "seen_bins": int(self.seen().size)}


def load(plan: Plan) -> PhotoPlan:
    """Alias of :meth:`PhotoPlan.from_plan`."""
    return PhotoPlan.from_plan(plan)


def check_photo_counts(values: str | Sequence[int]) -> list[int]:
    """``--photos 3,20``: positive integers, unique, ascending; a one-line ConfigError otherwise."""
    if isinstance(values, str):
        parts = [p.strip() for p in values.split(",")]
    else:
        parts = [str(v) for v in values]
    out: list[int] = []
    for p in parts:
        if not p:
            raise ConfigError(f"--photos {values!r}: an empty item (write e.g. 3,20)")
        try:
            k = int(p)
        except ValueError:
            raise ConfigError(
                f"--photos {values!r}: {p!r} is not a whole number of photos"
            ) from None
        if k < 1:
            raise ConfigError(f"--photos {values!r}: a plan needs at least 1 photo, not {k}")
        if k not in out:
            out.append(k)
    if not out:
        raise ConfigError("--photos needs at least one number of photos, e.g. 3,20")
    return sorted(out)


def on_rig(
    plan: PhotoPlan,
    bench: Bench,
    *,
    rig: str,
    limits_deg: tuple[float, float],
    options: BinningOptions | None = None,
    footprint_factor: float | None = None,
) -> PhotoPlan:
    """The same arm angles photographed on another rig: its coverage and footprint.

    The plan itself when the rig's identity is the plan's; otherwise a copy whose photos are
    what ``bench`` sees at the plan's angles (``meta["rig"]`` and ``meta["rig_identity"]`` the
    new rig's, ``meta["planned_on"]`` the old one).
    """
    from core.planning.footprint import footprint_theta_h, recorded_factor, sphere_diameter_px

    options = options or BinningOptions()
    ident = rig_identity(bench, limits_deg, options)
    if ident == plan.meta.get("rig_identity"):
        return plan
    low, high = limits_deg
    outside = [a for a in plan.angles_deg if not low - 1e-9 <= a <= high + 1e-9]
    if outside:
        raise ConfigError(
            f"rig {rig}: arm angle(s) {', '.join(f'{a:g}°' for a in outside)} of plan "
            f"{plan.name} lie outside its turntable limits [{low:g}°, {high:g}°]"
        )
    factor = recorded_factor(plan.meta) if footprint_factor is None else float(footprint_factor)
    theta_fp = footprint_theta_h(bench, factor=factor)
    cov = coverage(bench, plan.grid, plan.angles_deg, theta_fp=theta_fp, options=options)
    meta = {
        **plan.meta,
        "rig": rig,
        "rig_identity": ident,
        "planned_on": {"rig": plan.meta.get("rig"), "rig_identity": plan.meta.get("rig_identity")},
        "sphere_px": round(sphere_diameter_px(bench), 2),
        "footprint_theta_h_deg": math.degrees(theta_fp),
        "footprint_bins": footprint_bins(plan.grid, theta_fp),
        "turntable_limits_deg": [float(low), float(high)],
        "min_cos": options.min_cos,
    }
    out = PhotoPlan.from_coverage(plan.name, cov, np.arange(plan.k), meta=meta)
    out.method = plan.method
    return out
