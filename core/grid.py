"""The Rusinkiewicz half/diff grid of MERL tables, at any resolution.

A grid has ``n_th`` θh bins, ``n_td`` θd bins and ``n_pd`` φd bins over
θh, θd ∈ [0, π/2) and φd ∈ [0, π) (reciprocity folds φd + π onto φd).
The index maps are those of MERL's reference reader (``BRDFRead.cpp``),
generalised from (90, 90, 180) to any size:

- θh: ``floor(sqrt(θh / (π/2)) · n_th)``, θh ≤ 0 → 0 (bins dense near the peak);
- θd: ``floor(θd / (π/2) · n_td)``;
- φd: φd < 0 → φd + π, then ``floor(φd / π · n_pd)``;

each clamped to the valid range.

Tabulation convention
---------------------
A table stores one value per bin, and where in the bin that value was taken
matters (docs/reference-facts.md: ~27 % RMS on gold-paint). brdflab tabulates at the
**lower edge** of each bin, ``θh = (i/n_th)² · π/2``, ``θd = j/n_td · π/2``,
``φd = k/n_pd · π`` — the positions at which the MERL fitting code placed the
stored values. ``TABULATION = "lower-edge"`` names it wherever it is used;
``centres()`` gives the bin centres for validity and binning geometry.

Validity
--------
``valid`` is judged at bin centres (the bins metrics, corpora and reconstructions use);
``reachable`` holds every bin with any point where both directions are above the horizon —
the bins a lookup of a valid direction pair can land in. ``tabulation_points()`` is where a
table takes each reachable bin's value: the lower edge where that is valid, else a valid point
inside the bin (2,612 of MERL's bins, all near grazing).

Lookups
-------
``lookup_index(wi, wo)`` finds the bin of direction pairs as ``BRDFRead.cpp`` does, also at
exact bin edges: numpy's trigonometry for the bulk, the C library's for the few pairs within
rounding of an edge.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from core.coords import cosines, from_half_diff, half_diff
from core.errors import ConfigError

HALF_PI = np.pi / 2
#: Largest bin count per axis (also the bound ``core.merl`` accepts in a file header).
MAX_BINS = 4096
TABULATION = "lower-edge"
#: How close (in bins) an index argument must come to a bin edge for :meth:`Grid.lookup_index`
#: to convert the pair again with the C library's trigonometry.
EDGE_TOLERANCE = 1e-9
#: θh (degrees) below which a bin belongs to the specular peak: where a lab camera's pixels
#: integrate the BRDF over more than one bin (a binned pixel spans ~0.14° at the mirror point of
#: an 840-pixel sphere; MERL's first ten θh bins end below 1.1°).
PEAK_THETA_H_DEG = 1.0


@dataclass(frozen=True)
class Grid:
    """Bin layout of an isotropic BRDF table.

    Parameters
    ----------
    n_th, n_td, n_pd : int
        Number of θh, θd and φd bins. MERL's files are (90, 90, 180).
    """

    n_th: int = 90
    n_td: int = 90
    n_pd: int = 180

    def __post_init__(self) -> None:
        for name in ("n_th", "n_td", "n_pd"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or not 1 <= value <= MAX_BINS:
                raise ValueError(
                    f"grid size {name} must be an integer in 1..{MAX_BINS}, got {value!r}"
                )

    @property
    def shape(self) -> tuple[int, int, int]:
        """(n_th, n_td, n_pd)."""
        return (self.n_th, self.n_td, self.n_pd)

    @property
    def size(self) -> int:
        """Number of bins per channel."""
        return self.n_th * self.n_td * self.n_pd

    # -- angle -> index -------------------------------------------------------------------------

    def theta_h_index(self, theta_h: np.ndarray) -> np.ndarray:
        """θh (radians) → bin index, non-linear as in the reference reader."""
        return _clamped_floor(self._theta_h_arg(theta_h), self.n_th)

    def theta_d_index(self, theta_d: np.ndarray) -> np.ndarray:
        """θd (radians) → bin index."""
        return _clamped_floor(self._theta_d_arg(theta_d), self.n_td)

    def phi_d_index(self, phi_d: np.ndarray) -> np.ndarray:
        """φd (radians, any sign in [-π, π]) → bin index, folded by reciprocity."""
        return _clamped_floor(self._phi_d_arg(phi_d), self.n_pd)

    def index_args(
        self, theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(θh, θd, φd) → the continuous indices :meth:`index` floors: a bin's index plus the
        position within it."""
        return self._theta_h_arg(theta_h), self._theta_d_arg(theta_d), self._phi_d_arg(phi_d)

    # The index functions' arguments before the floor, in the reference reader's arithmetic.

    def _theta_h_arg(self, theta_h: np.ndarray) -> np.ndarray:
        theta_h = np.asarray(theta_h, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return np.sqrt(np.maximum(theta_h, 0.0) / HALF_PI * self.n_th * self.n_th)

    def _theta_d_arg(self, theta_d: np.ndarray) -> np.ndarray:
        return np.asarray(theta_d, dtype=np.float64) / HALF_PI * self.n_td

    def _phi_d_arg(self, phi_d: np.ndarray) -> np.ndarray:
        phi_d = np.asarray(phi_d, dtype=np.float64)
        phi_d = np.where(phi_d < 0.0, phi_d + np.pi, phi_d)
        return phi_d / np.pi * self.n_pd

    def lookup_index(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """Flat bin index (within a channel) of direction pairs, as MERL's reference reader finds.

        :func:`core.coords.half_diff` with numpy's trigonometry, which may differ from the C
        library's by an ulp; where that could matter — an index argument within ``EDGE_TOLERANCE``
        (plus a margin that grows as θd → 0, where φd is ill-conditioned) of a bin edge — the
        pair is converted again with the C library's functions (``half_diff(..., libm=True)``).
        So the bins are those of ``BRDFRead.cpp`` compiled against the same C library, also on
        structured sets (in-plane and mirror pairs, whole-degree angles) whose angles fall on
        bin edges.

        Parameters
        ----------
        wi, wo : ndarray, shape (N, 3) or (3,)
            Unit directions in the local frame (z = normal).

        Returns
        -------
        ndarray, shape (N,), intp
        """
        wi, wo = np.broadcast_arrays(
            np.atleast_2d(np.asarray(wi, dtype=np.float64)),
            np.atleast_2d(np.asarray(wo, dtype=np.float64)),
        )
        th, _, td, pd = half_diff(wi, wo)
        args = self.index_args(th, td, pd)
        flat = self.flat_index(
            *(_clamped_floor(a, n) for a, n in zip(args, self.shape, strict=True))
        )
        # An ulp of φh or θh moves the difference vector by ~1e-16, so θd and φd by ~1e-16/sin θd
        # radians; EDGE_TOLERANCE and 1e-11·n/sin θd (bins) leave a margin of about 10⁴.
        with np.errstate(divide="ignore", invalid="ignore"):
            margin = EDGE_TOLERANCE + 1e-11 * max(self.n_td, self.n_pd) / np.abs(np.sin(td))
        # θh and θd cannot round past the ends of their range (acos ≥ 0; the index clamps at the
        # top), φd can: −0 folds to π, the last bin.
        near = (
            _near_edge(args[0], EDGE_TOLERANCE, self.n_th)
            | _near_edge(args[1], margin, self.n_td)
            | _near_edge(args[2], margin)
        )
        if near.any():
            th, _, td, pd = half_diff(wi[near], wo[near], libm=True)
            flat[near] = self.flat_index(*self.index(th, td, pd))
        return flat

    def trilinear_corners(
        self, theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The eight tabulation positions a trilinear lookup at these angles blends.

        Positions are the bins' lower edges; θh is interpolated in its square-root index
        space, θd and θh clamp at their last bin, φd wraps with period π (reciprocity).

        Parameters
        ----------
        theta_h, theta_d, phi_d : ndarray, shape (N,)
            Radians.

        Returns
        -------
        index : ndarray, shape (8, N), int64
            Flat indices within one channel block.
        weight : ndarray, shape (8, N), float64
            Summing to 1 per point.
        """
        u = np.sqrt(np.clip(theta_h, 0.0, HALF_PI) / HALF_PI) * self.n_th
        v = np.clip(theta_d, 0.0, HALF_PI) / HALF_PI * self.n_td
        w = np.mod(phi_d, np.pi) / np.pi * self.n_pd
        axes = []
        for coord, n, wrap in ((u, self.n_th, False), (v, self.n_td, False), (w, self.n_pd, True)):
            i0 = np.floor(coord).astype(np.int64)
            t = coord - i0
            if wrap:
                i0, i1 = i0 % n, (i0 + 1) % n
            else:
                i0 = np.clip(i0, 0, n - 1)
                i1 = np.minimum(i0 + 1, n - 1)
                t = np.where(i0 == n - 1, 0.0, t)
            axes.append(((i0, 1.0 - t), (i1, t)))
        index, weight = [], []
        for ia, wa in axes[0]:
            for ib, wb in axes[1]:
                for ic, wc in axes[2]:
                    index.append(self.flat_index(ia, ib, ic))
                    weight.append(wa * wb * wc)
        return np.stack(index), np.stack(weight)

    def flat_index(self, i_th: np.ndarray, i_td: np.ndarray, i_pd: np.ndarray) -> np.ndarray:
        """Index within one channel block: ``i_pd + n_pd·(i_td + n_td·i_th)``."""
        return np.asarray(i_pd) + self.n_pd * (np.asarray(i_td) + self.n_td * np.asarray(i_th))

    def unravel(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inverse of :meth:`flat_index`."""
        i_th, i_td, i_pd = np.unravel_index(np.asarray(flat), self.shape)
        return i_th, i_td, i_pd

    def index(
        self, theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(θh, θd, φd) → (i_th, i_td, i_pd)."""
        return self.theta_h_index(theta_h), self.theta_d_index(theta_d), self.phi_d_index(phi_d)

    # -- index -> angle -------------------------------------------------------------------------

    def theta_h_edges(self) -> np.ndarray:
        """θh bin edges, shape (n_th + 1,), radians: ``(i/n_th)² · π/2``."""
        return (np.arange(self.n_th + 1) / self.n_th) ** 2 * HALF_PI

    def theta_d_edges(self) -> np.ndarray:
        """θd bin edges, shape (n_td + 1,), radians."""
        return np.arange(self.n_td + 1) / self.n_td * HALF_PI

    def theta_h_bins_below(self, theta_h: float) -> int:
        """How many θh bins (from 0) have their lower edge below ``theta_h`` radians."""
        return int(np.count_nonzero(self.theta_h_edges()[:-1] < theta_h))

    def theta_d_below(self, limit_deg: float) -> np.ndarray:
        """Bool (n_td,): θd bins whose whole range lies at or below ``limit_deg`` degrees."""
        return np.degrees(self.theta_d_edges()[1:]) <= limit_deg + 1e-9

    def phi_d_edges(self) -> np.ndarray:
        """φd bin edges, shape (n_pd + 1,), radians."""
        return np.arange(self.n_pd + 1) / self.n_pd * np.pi

    def positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """1-D tabulation positions (lower edges) of θh, θd, φd; see the module notes."""
        return self.theta_h_edges()[:-1], self.theta_d_edges()[:-1], self.phi_d_edges()[:-1]

    def centres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """1-D bin centres of θh, θd, φd (θh centre in the index's square-root space)."""
        th = ((np.arange(self.n_th) + 0.5) / self.n_th) ** 2 * HALF_PI
        td = (np.arange(self.n_td) + 0.5) / self.n_td * HALF_PI
        pd = (np.arange(self.n_pd) + 0.5) / self.n_pd * np.pi
        return th, td, pd

    def mesh(self, *, where: str = "positions") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """3-D arrays (θh, θd, φd) of shape ``self.shape`` at ``"positions"`` or ``"centres"``."""
        axes = self.positions() if where == "positions" else self.centres()
        return np.meshgrid(*axes, indexing="ij")

    @cached_property
    def valid(self) -> np.ndarray:
        """Bool mask, shape ``self.shape``: both directions above the horizon at the bin centre."""
        th, td, pd = self.centres()
        a = np.cos(td)[None, :, None] * np.cos(th)[:, None, None]
        b = (np.sin(td)[None, :, None] * np.cos(pd)[None, None, :]) * np.sin(th)[:, None, None]
        mask = (a - b > 0) & (a + b > 0)
        mask.setflags(write=False)
        return mask

    @property
    def reachable(self) -> np.ndarray:
        """Bool mask, shape ``self.shape``: bins that hold *any* point with both directions above
        the horizon — the bins a lookup of a valid direction pair can land in.

        Both cosines are positive where ``cos θd cos θh > |sin θd cos φd sin θh|``, easiest at
        the lowest θh and θd of a bin and at the φd nearest π/2, so a bin holds a valid point
        when that corner does (the upper φd edge of a bin below π/2 as a limit from inside).
        A superset of :attr:`valid` (centres) and of the bins valid at their lower edges.
        """
        return _tabulation_points(self)[1]

    def tabulation_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """3-D arrays (θh, θd, φd) of shape ``self.shape``: where a table takes each bin's value.

        The **lower edge** (:meth:`positions`) where both directions are above the horizon
        there; in the other :attr:`reachable` bins a valid point inside the bin instead — the
        centre where that is valid, else the middle of the valid part of the segment from the
        bin's most valid corner (lowest θh and θd, φd nearest π/2) to its centre. Unreachable
        bins get their lower edge (a table leaves them unmeasured). Read-only arrays.
        """
        return _tabulation_points(self)[0]

    def __str__(self) -> str:
        return f"{self.n_th}x{self.n_td}x{self.n_pd}"


MERL_GRID = Grid(90, 90, 180)


def _both_up(theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray) -> np.ndarray:
    """Both directions strictly above the horizon, judged on the vectors ``from_half_diff`` makes
    (what a material's ``eval`` tests): the cosine formula, and the vectors where it is close."""
    ci, co = (np.ravel(c) for c in cosines(theta_h, theta_d, phi_d))
    up = (ci > 0) & (co > 0)
    close = np.flatnonzero(np.minimum(np.abs(ci), np.abs(co)) < 1e-9)
    if close.size:
        th, td, pd = (np.ravel(a)[close] for a in np.broadcast_arrays(theta_h, theta_d, phi_d))
        wi, wo = from_half_diff(th, td, pd)
        up[close] = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return up


@functools.lru_cache(maxsize=4)
def _tabulation_points(
    grid: Grid,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """:meth:`Grid.tabulation_points` and :attr:`Grid.reachable` (read-only, shared by equal
    grids)."""

    # 1-D axes shaped to broadcast over the grid: (n_th, 1, 1), (1, n_td, 1), (1, 1, n_pd).
    def axes(th, td, pd):
        return th[:, None, None], td[None, :, None], pd[None, None, :]

    lower = axes(*grid.positions())
    at_edge = _both_up(*lower)
    # The corner where the cosines are largest; the bin holds a valid point iff it is valid
    # there (strictly, so that points just inside it are valid too).
    pd_best = np.clip(HALF_PI, grid.phi_d_edges()[:-1], grid.phi_d_edges()[1:])
    best = axes(grid.positions()[0], grid.positions()[1], pd_best)
    reach = at_edge | _both_up(*best)
    todo = np.flatnonzero(reach & ~at_edge)

    def at(points):
        return np.stack([np.broadcast_to(a, grid.shape).ravel()[todo] for a in points])

    corner, centre = at(best), at(axes(*grid.centres()))

    def along(t: np.ndarray) -> np.ndarray:
        return corner + t * (centre - corner)

    # Validity along the segment is an interval [0, t*): the cosines only fall from the corner
    # towards the centre. Bisect for t*, then take its middle (t = 1 where the centre is valid).
    lo, hi = np.zeros(todo.size), np.ones(todo.size)
    centre_ok = _both_up(*centre)
    for _ in range(60):
        mid = (lo + hi) / 2
        ok = _both_up(*along(mid))
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    t = np.where(centre_ok, 1.0, lo / 2)
    flat = np.arange(grid.size)[todo]
    for _ in range(60):  # within rounding of the boundary or of the bin's own edge: go closer
        p = along(t)
        good = _both_up(*p) & (grid.flat_index(*grid.index(*p)) == flat)
        if good.all():
            break
        t = np.where(good, t, t / 2)
    points = [np.broadcast_to(a, grid.shape).flatten() for a in lower]
    for axis in range(3):
        points[axis][todo[good]] = p[axis][good]
    reach[todo[~good]] = False  # a sliver thinner than rounding: no point of it can be named
    shaped = tuple(a.reshape(grid.shape) for a in points)
    for a in (*shaped, reach):
        a.setflags(write=False)
    return shaped, reach.reshape(grid.shape)


def _near_edge(t: np.ndarray, tol: np.ndarray | float, interior: int | None = None) -> np.ndarray:
    """Where ``t`` lies within ``tol`` of an integer (NaN: nowhere); with ``interior = n``, of
    an integer in 1..n−1 only."""
    with np.errstate(invalid="ignore"):
        k = np.round(t)
        near = np.abs(t - k) <= tol
        if interior is not None:
            near &= (k >= 1) & (k <= interior - 1)
    return near


def _clamped_floor(t: np.ndarray, n: int) -> np.ndarray:
    # NaN maps to bin 0, as the reader's int cast of a failed comparison chain would.
    t = np.nan_to_num(t, nan=0.0, posinf=n - 1, neginf=0.0)
    return np.clip(np.floor(t), 0, n - 1).astype(np.intp)


def parse_grid(text: str) -> Grid:
    """``"90x90x180"`` → ``Grid(90, 90, 180)``; a ConfigError names what is wrong."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        sizes = [int(p) for p in parts]
        if len(sizes) != 3:
            raise ValueError
    except ValueError:
        raise ConfigError(f"grid must look like 90x90x180, got {text!r}") from None
    try:
        return Grid(*sizes)
    except ValueError as err:
        raise ConfigError(f"grid {text}: {err}") from None
