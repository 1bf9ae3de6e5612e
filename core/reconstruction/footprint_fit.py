"""A non-negative fit of the corpus tables to what a sphere rig's pixels measure.

A photo of a sphere measures a whole θh × φd slice at θd ≈ half the phase angle, every bin it
sees with as many samples as pixels fall in it — except near the specular peak: a pixel sees
the BRDF averaged over its footprint, so the bins with θh below the footprint
(``footprint_theta_h``, about 1/D radians for a sphere D binned pixels across) hold *footprint
means*, not bin values. This method (``footprint-fit``) fits the corpus's tables to both:

- every seen bin at or above the footprint, a row weighted by its sample count n as
  n/(n + n₀) (:data:`COUNT_HALF`: the inverse variance of the bin's mean when the model's misfit
  dominates the noise), in the cosine-weighted domain f·cos θi·cos θo (what a renderer sees,
  the metric it is scored in);
- for each θd whose sub-footprint bins hold values, **one footprint equation**: the
  solid-angle mean of the model over the sub-footprint bins of that θd (θh from 0 to the
  footprint, the last bin by the part of it below) equals the count-weighted mean of what the
  pixels gave there. Its weight is that of the sub-footprint bins it stands for (their number
  times their mean cos θi·cos θo squared, times ``footprint_weight``).

The fit is non-negative least squares (NNLS) with a small ridge towards a prior, per channel,
over that channel's M corpus tables: a non-negative combination of measured BRDFs, so it never
explodes and it fills everything the rig cannot resolve (θh below the footprint, θd beyond the
grazing limit, θd no photo covers) from the corpus. Two fits make the table:

- a **global** fit to every row and every footprint equation gives the sub-footprint bins (the
  peak's shape comes from the materials that explain the footprint means *and* the resolved
  flanks at every θd together);
- a **local** fit per θd slice, the rows weighted by a Gaussian window in θd (``window_deg``)
  and ridged towards the global coefficients, gives the bins at and above the footprint: the
  combination that explains the nearby slices best, not the whole table on average. Measured
  on the paper's four held-out materials from 20 ideal photos on the simulated rig, this took
  the error outside the peak from 5–13 % to 1.3–1.7 % (``docs/photo-plans.md``);
- with ``peak_window_deg`` > 0, a **peak** fit per θd slice, windowed the same way, gives the
  bins of the specular peak (θh below ``peak_theta_h_deg``, 1°: the sub-footprint bins and the
  few bins a pixel's area spans beside them). It is fitted to the peak's rows and the footprint
  equations only: the whole slice's rows, thousands of bins of the lobe's flanks and the
  diffuse part, would otherwise choose the combination and leave the peak's shape to
  whichever tables explain them. At MERL resolution (photos-20 on ``--rig sim``), it took the
  ideal's cosine-weighted median of 12 corpus materials fitted from the others from 6.72 to
  6.18 % (``docs/photo-plans.md``).

Between the θd the photos reach (farther than ``gap_windows`` windows from every slice with
rows), the local and peak coefficients are interpolated linearly in θd between the fitted
slices either side, and beyond them held at the outermost. The window alone would copy the
nearer side's fit up to the middle of a gap and jump there, and beyond the photos it is the
fit of the edge slice's few rows alone: from one photo that made 1,285 % of dark-red-paint
(38.9 % held). From 20 photos the gaps took the paper's four measured end to end from 6.44 to
5.90 % (median).

With the pixels' view of the peak (``peak``), the estimate's peak is then scaled θd by θd so
that what those pixels see of it is what they measured (:func:`correct_peak`). With both, the
paper's four measured end to end from 20 photos went from 7.06 to 6.44 % (median).

It never refuses for missing bins: with nothing measured in a channel it returns the corpus
mean. The same solve runs from Gram matrices (:func:`solve`), which is how
``core.planning`` scores arm angles by leave-one-material-out without building tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse
from scipy.optimize import lsq_linear, nnls

from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.grid import PEAK_THETA_H_DEG, Grid
from core.metrics import cosine_weights
from core.plans import Plan
from core.reconstruction.reconstruct import method, sample_counts
from core.tabulate import blend_corners, cell_means, corner_weights

NAME = "footprint-fit"
#: Relative ridge of the global fit (towards the scaled corpus mean), times trace(G)/M.
GLOBAL_RIDGE = 1e-6
#: Relative ridge of the local fits (towards the global coefficients).
LOCAL_RIDGE = 1e-4
#: Width (σ, degrees of θd) of the local fits' window.
WINDOW_DEG = 4.0
#: Weight of a footprint equation relative to the sub-footprint bins it stands for.
FOOTPRINT_WEIGHT = 1.0
#: Samples at which a bin's weight is half its most: the weight is n/(n + n₀). With the model's
#: misfit (the truth is not a combination of corpus tables: ~5–20 %) far above the noise of one
#: sample (~2 %), the inverse variance (σ_model² + σ_noise²/n)⁻¹ ∝ n/(n + σ_noise²/σ_model²)
#: saturates from the first sample; n₀ = (2 %/9 %)² ≈ 0.05. So a bin seen twice counts little
#: more than once, and a photo repeating another adds almost nothing.
COUNT_HALF = 0.05
#: The peak correction's smoothness along θh (second differences) and its pull towards no
#: correction, relative to its rows' weight (:func:`correct_peak`). Chosen on 12 corpus
#: materials fitted from the others, photos-20 at MERL resolution (docs/photo-plans.md).
PEAK_SMOOTH = 1.0
PEAK_PULL = 0.1
#: A θd slice farther than this many windows from every slice with rows lies in a gap between
#: the photos or beyond them: its local and peak fits are interpolated between the fitted
#: slices either side, and held beyond the outermost, where the window would copy the nearer
#: slice's (docs/photo-plans.md: 24 corpus materials at photos-20; photos-1 stops exploding).
GAP_WINDOWS = 1.0
#: Least measured bins in a θd slice's view of the peak for it to get a correction of its own.
PEAK_MIN_ROWS = 4
#: Bounds of the peak correction's factor.
PEAK_FACTOR = (0.2, 5.0)
#: Plan meta keys this method reads.
META_FOOTPRINT = "footprint_theta_h_deg"


@dataclass(frozen=True)
class Options:
    """The fit's settings (the defaults are the module constants).

    Attributes
    ----------
    footprint_theta_h : float
        Radians; bins whose lower θh edge lies below it are footprint means (0: none).
    footprint_weight : float
        ≥ 0; 0 drops the footprint equations.
    window_deg : float
        σ of the local fits' θd window at and above the footprint; 0 or less: the global fit.
    peak_window_deg : float
        σ of the peak fits' θd window (those fits take the footprint equations too); 0 or
        less (the default): the global fit below the footprint, the local fits above.
    peak_theta_h_deg : float
        Degrees ≥ 0; with ``peak_window_deg`` > 0, the bins whose lower θh edge lies below it
        (or below the footprint) are the peak's: its fits take their rows alone and make them.
    gap_windows : float
        ≥ 0, in windows (``window_deg`` for the local fits, ``peak_window_deg`` for the peak's);
        a θd slice farther than that from every slice with the fit's rows takes coefficients
        interpolated linearly in θd between the fitted slices on either side, held beyond the
        outermost; 0: the window's fit everywhere (in a gap or beyond the photos, the nearest
        slice's rows alone).
    global_ridge, local_ridge : float
        Relative ridges (> 0).
    cell_mean_rows : bool
        Fit the measured bins to each table's mean over the bin (:func:`core.tabulate.cell_means`,
        what pixels falling over the bin see of a continuous BRDF), not to its lower-edge value;
        the estimate is made of the lower-edge values either way.
    peak_correction : bool
        With a view of the pixels near the peak, scale the estimate's peak so that what those
        pixels see of it is what they measured (:func:`correct_peak`).
    """

    footprint_theta_h: float = 0.0
    footprint_weight: float = FOOTPRINT_WEIGHT
    window_deg: float = WINDOW_DEG
    peak_window_deg: float = 0.0
    peak_theta_h_deg: float = PEAK_THETA_H_DEG
    gap_windows: float = GAP_WINDOWS
    global_ridge: float = GLOBAL_RIDGE
    local_ridge: float = LOCAL_RIDGE
    cell_mean_rows: bool = True
    peak_correction: bool = True

    def __post_init__(self) -> None:
        for name in (
            "footprint_theta_h",
            "footprint_weight",
            "peak_theta_h_deg",
            "gap_windows",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be a finite number ≥ 0, got {v}")
        for name in ("global_ridge", "local_ridge"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {v}")
        for name in ("window_deg", "peak_window_deg"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{name} must be finite, got {getattr(self, name)}")

    def fit_meta(self) -> dict:
        """The settings a photo plan records under ``meta["fit"]`` (the footprint apart)."""
        return {
            "footprint_weight": self.footprint_weight,
            "window_deg": self.window_deg,
            "peak_window_deg": self.peak_window_deg,
            "peak_theta_h_deg": self.peak_theta_h_deg,
            "gap_windows": self.gap_windows,
            "global_ridge": self.global_ridge,
            "local_ridge": self.local_ridge,
            "cell_mean_rows": self.cell_mean_rows,
            "peak_correction": self.peak_correction,
        }

    @classmethod
    def of_plan(cls, plan: Plan | None, **overrides: Any) -> Options:
        """The plan's footprint and ``meta["fit"]`` settings, then ``overrides`` (not None)."""
        kw: dict[str, Any] = {"footprint_theta_h": footprint_of(plan)}
        fit = plan.meta.get("fit") if plan is not None else None
        if isinstance(fit, dict):
            for key in (
                "footprint_weight",
                "window_deg",
                "peak_window_deg",
                "peak_theta_h_deg",
                "gap_windows",
            ):
                if isinstance(fit.get(key), int | float):
                    kw[key] = float(fit[key])
            for key in ("global_ridge", "local_ridge"):
                if isinstance(fit.get(key), int | float) and fit[key] > 0:
                    kw[key] = float(fit[key])
            for key in ("cell_mean_rows", "peak_correction"):
                if isinstance(fit.get(key), bool):
                    kw[key] = fit[key]
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**kw)


# -- the footprint on a grid --------------------------------------------------------------------


def footprint_bins(grid: Grid, theta_h: float) -> int:
    """How many θh bins lie (partly) below the footprint: those whose lower edge is below it."""
    return grid.theta_h_bins_below(theta_h) if theta_h > 0 else 0


def footprint_solid_angle(grid: Grid, theta_h: float) -> np.ndarray:
    """Per θh bin, the solid angle (per unit azimuth) of its part below the footprint.

    ``cos(lower edge) − cos(min(upper edge, footprint))``, 0 from :func:`footprint_bins` on:
    the weight of each θh bin in the solid-angle mean a pixel at the mirror point integrates.
    """
    e = grid.theta_h_edges()
    if not theta_h > 0:
        return np.zeros(grid.n_th)
    return np.clip(np.cos(e[:-1]) - np.cos(np.minimum(e[1:], theta_h)), 0.0, None)


def footprint_of(plan: Plan | None) -> float:
    """The footprint θh (radians) a plan records (a photo plan's ``footprint_theta_h_deg``),
    or 0."""
    if plan is None:
        return 0.0
    try:
        v = float(plan.meta.get(META_FOOTPRINT, 0.0))
    except (TypeError, ValueError):
        return 0.0
    return math.radians(v) if math.isfinite(v) and v > 0 else 0.0


class Layout:
    """The valid bins of a grid and what the fit needs to know of each.

    Attributes
    ----------
    grid : Grid
    valid : ndarray of int64, (n,)
        Flat indices of the valid bins (the corpus matrix's columns).
    cw : ndarray (n,)
        cos θi·cos θo at each.
    i_th, i_td : ndarray of int, (n,)
    n_fp : int
        :func:`footprint_bins`.
    sub : ndarray of bool, (n,)
        Below the footprint.
    slices : list of ndarray
        Per θd index, the columns at or above the footprint.
    n_peak : int
        θh bins (from 0) of the peak: below ``peak_theta_h`` or the footprint.
    near : list of ndarray
        Per θd index, the columns of ``slices`` in the peak.
    groups : list of ndarray
        Per θd index, the columns below the footprint.
    group_w : list of ndarray
        Their solid-angle weights (:func:`footprint_solid_angle`), normalised to sum 1.
    """

    def __init__(self, grid: Grid, footprint_theta_h: float, peak_theta_h: float = 0.0) -> None:
        self.grid = grid
        self.valid = np.flatnonzero(grid.valid.ravel())
        self.cw = cosine_weights(grid).ravel()[self.valid]
        self.i_th, self.i_td, _ = grid.unravel(self.valid)
        self.n_fp = footprint_bins(grid, footprint_theta_h)
        self.sub = self.i_th < self.n_fp
        self.n_peak = max(self.n_fp, grid.theta_h_bins_below(peak_theta_h))
        sa = footprint_solid_angle(grid, footprint_theta_h)
        order = np.argsort(self.i_td, kind="stable")
        bounds = np.searchsorted(self.i_td[order], np.arange(grid.n_td + 1))
        self.slices, self.near, self.groups, self.group_w = [], [], [], []
        for d in range(grid.n_td):
            cols = order[bounds[d] : bounds[d + 1]]
            self.slices.append(cols[~self.sub[cols]])
            self.near.append(cols[~self.sub[cols] & (self.i_th[cols] < self.n_peak)])
            g = cols[self.sub[cols]]
            w = sa[self.i_th[g]]
            if g.size and w.sum() <= 0:
                w = np.ones(g.size)
            self.groups.append(g)
            self.group_w.append(w / w.sum() if g.size else w)
        self.td_deg = np.degrees(grid.theta_d_edges()[:-1] + 0.5 * math.pi / 2 / grid.n_td)

    @classmethod
    def of(cls, grid: Grid, options: Options) -> Layout:
        """The layout ``options`` fit on: their footprint and their peak."""
        return cls(grid, options.footprint_theta_h, math.radians(options.peak_theta_h_deg))

    def in_peak(self, cols: np.ndarray) -> np.ndarray:
        """Which of the valid columns ``cols`` lie in the peak (θh index < :attr:`n_peak`)."""
        return self.i_th[cols] < self.n_peak

    def columns(self, bins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The columns of flat grid ``bins`` (ascending), and which of them are valid."""
        cols = np.searchsorted(self.valid, bins)
        inside = (cols < self.valid.size) & (
            self.valid[np.minimum(cols, self.valid.size - 1)] == bins
        )
        return cols[inside], inside

    def group_weight(self, d: int, footprint_weight: float) -> float:
        """Weight of θd ``d``'s footprint equation: its bins' number times their mean cw²."""
        g = self.groups[d]
        if not g.size:
            return 0.0
        return float(footprint_weight * g.size * np.mean(self.cw[g]) ** 2)


# -- the solve ------------------------------------------------------------------------------------


def nnls_gram(G: np.ndarray, h: np.ndarray, ridge: float, prior: np.ndarray) -> np.ndarray:
    """argmin over a ≥ 0 of aᵀGa − 2hᵀa + λ‖a − prior‖², λ = ridge·trace(G)/q (or ridge if 0).

    Always finite: the ridge makes the problem strictly convex.
    """
    q = G.shape[0]
    scale = float(np.trace(G)) / q
    lam = ridge * scale if scale > 0 else 1.0
    A = G + lam * np.eye(q)
    b = h + lam * prior
    try:
        L = np.linalg.cholesky(A)
    except np.linalg.LinAlgError:  # round-off on a near-singular Gram: more ridge
        lam2 = max(lam, 1e-8 * max(scale, 1.0)) * 100
        A = G + lam2 * np.eye(q)
        b = h + lam2 * prior
        L = np.linalg.cholesky(A)
    coef, _ = nnls(L.T, np.linalg.solve(L, b), maxiter=50 * q)
    return coef


def _window(td_deg: np.ndarray, t: int, sigma: float, data: np.ndarray) -> np.ndarray:
    """Gaussian weights in θd around slice ``t`` over the slices with data, max 1; where they
    underflow (far from every measured slice), the nearest measured slice alone."""
    k = np.exp(-0.5 * ((td_deg - td_deg[t]) / sigma) ** 2) * data
    if k.max() < 1e-12:
        dist = np.abs(td_deg - td_deg[t])
        k = ((dist == np.min(dist[data])) & data).astype(float)
    return k / k.max()


def _gap(td_deg: np.ndarray, data: np.ndarray, reach: float) -> np.ndarray:
    """The slices farther than ``reach`` degrees (> 0; else none) from every slice with data,
    when there is one."""
    if not (reach > 0 and data.any()):
        return np.zeros(td_deg.size, bool)
    return np.min(np.abs(td_deg[:, None] - td_deg[data][None, :]), axis=1) > reach


def solve(
    slice_grams: np.ndarray,
    slice_rhs: np.ndarray,
    fp_grams: np.ndarray,
    fp_rhs: np.ndarray,
    td_deg: np.ndarray,
    prior: np.ndarray,
    options: Options,
    *,
    peak_grams: np.ndarray | None = None,
    peak_rhs: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The global, per-slice local and per-slice peak coefficients from the rows' Grams.

    Parameters
    ----------
    slice_grams : ndarray (n_td, q, q)
        Per θd slice, Σ wᵦ aᵦaᵦᵀ over its rows (aᵦ the tables at bin b, cosine-weighted).
    slice_rhs : ndarray (n_td, q)
        Σ wᵦ aᵦ yᵦ.
    fp_grams, fp_rhs : ndarray (n_td, q, q), (n_td, q)
        Per θd, its footprint equation's part (0 where it has none).
    td_deg : ndarray (n_td,)
        Slice centres, degrees.
    prior : ndarray (q,)
        The global fit's ridge target (the scaled corpus mean).
    options : Options
    peak_grams, peak_rhs : ndarray (n_td, q, q), (n_td, q), keyword-only
        The part of ``slice_grams`` and ``slice_rhs`` from the peak's rows
        (:attr:`Layout.near`): with the footprint's, the peak fits' rows. None: the whole
        slices'.

    Returns
    -------
    a_global : ndarray (q,)
    a_local : ndarray (n_td, q) or None
        The bins at and above the footprint; None when ``options.window_deg`` ≤ 0 (the global
        fit there).
    a_peak : ndarray (n_td, q) or None
        The bins of the peak (below the footprint, and :attr:`Layout.near`); None when
        ``options.peak_window_deg`` ≤ 0 (the global fit below the footprint, the local above).
    """
    G = slice_grams.sum(axis=0) + fp_grams.sum(axis=0)
    h = slice_rhs.sum(axis=0) + fp_rhs.sum(axis=0)
    a_global = nnls_gram(G, h, options.global_ridge, prior)
    n_td = slice_grams.shape[0]
    rows = np.array([np.trace(g) > 0 for g in slice_grams])
    fps = np.array([np.trace(g) > 0 for g in fp_grams])
    # Fitted to the whole slices, the peak's fit is local only within two windows of a
    # footprint equation (farther, the global fit does better). Fitted to the peak's own rows,
    # it is local wherever they are, and its ridge (and its fallback) is the global fit of those
    # rows: the whole table's combination is no prior for the peak's shape.
    fp_near: np.ndarray | None = fps
    peak_target = a_global
    if peak_grams is None or peak_rhs is None:
        peak_grams, peak_rhs = slice_grams, slice_rhs
    elif options.peak_window_deg > 0:
        fp_near = None
        peak_target = nnls_gram(
            peak_grams.sum(axis=0) + fp_grams.sum(axis=0),
            peak_rhs.sum(axis=0) + fp_rhs.sum(axis=0),
            options.global_ridge,
            prior,
        )
    peaks = np.array([np.trace(g) > 0 for g in peak_grams])
    out: list[np.ndarray | None] = []
    for sigma, grams, rhs, data, near, target in (
        (options.window_deg, slice_grams, slice_rhs, rows, None, a_global),
        (
            options.peak_window_deg,
            peak_grams + fp_grams,
            peak_rhs + fp_rhs,
            peaks | fps,
            fp_near,
            peak_target,
        ),
    ):
        if not sigma > 0:
            out.append(None)
            continue
        a = np.empty((n_td, a_global.size))
        q = a_global.size
        flat = np.ascontiguousarray(grams).reshape(n_td, q * q)  # one copy, not one a slice
        # Beyond a window's reach of the data, the window's fit is the nearest slice's rows
        # alone (one photo: the edge of its θd, a few grazing rows, a combination that explodes
        # at every other θd); there the fits are interpolated between, and held beyond, the
        # slices the windows reach.
        reach = options.gap_windows * sigma
        gap = _gap(td_deg, data, reach) if near is None else np.zeros(n_td, bool)
        for t in range(n_td):
            far = near is not None and (
                not near.any() or np.min(np.abs(td_deg[near] - td_deg[t])) > 2 * sigma
            )
            if not data.any() or far:
                a[t] = target
                continue
            if gap[t]:
                continue
            k = _window(td_deg, t, sigma, data)
            a[t] = nnls_gram((k @ flat).reshape(q, q), k @ rhs, options.local_ridge, target)
        if gap.any():  # linear in θd between the fitted slices either side, held beyond
            fitted = ~gap
            for j in range(q):
                a[gap, j] = np.interp(td_deg[gap], td_deg[fitted], a[fitted, j])
        out.append(a)
    return a_global, out[0], out[1]


def add_rows(
    grams: np.ndarray,
    peak_grams: np.ndarray,
    layout: Layout,
    d: int,
    A: np.ndarray,
    w: np.ndarray,
    cols: np.ndarray,
) -> np.ndarray:
    """Add rows ``A`` (M, k) of valid columns ``cols`` (k,), weighted ``w`` (k,), to θd ``d``'s
    Gram in ``grams`` (n_td, M, M), and the part of the peak's columns to ``peak_grams``;
    returns which rows are the peak's (bool, (k,))."""
    G = (A * w) @ A.T
    grams[d] += G
    k = layout.in_peak(cols)
    if k.all():
        peak_grams[d] += G
    elif k.any():
        peak_grams[d] += (A[:, k] * w[k]) @ A[:, k].T
    return k


def count_weight(n: np.ndarray) -> np.ndarray:
    """A bin's weight from its samples: n/(n + :data:`COUNT_HALF`), 0 for none."""
    n = np.asarray(n, dtype=np.float64)
    return np.where(n > 0, n / (n + COUNT_HALF), 0.0)


def prior_scale(mean_rows: np.ndarray, y: np.ndarray, w: np.ndarray) -> float:
    """The non-negative scale s with s·(corpus mean) closest to the rows (1 when nothing says)."""
    den = float(np.sum(w * mean_rows * mean_rows))
    if den <= 0:
        return 1.0
    s = float(np.sum(w * mean_rows * y)) / den
    return s if s > 0 and math.isfinite(s) else 1.0


# -- from a measured table ------------------------------------------------------------------------


def channel_tables(
    corpus: Any, channel: int, valid: np.ndarray, *, cell_mean: bool = False
) -> np.ndarray:
    """Channel ``channel`` of every corpus table at the valid bins, (M, n) float32.

    With ``cell_mean``, each table's :func:`core.tabulate.cell_means` instead: what the pixels
    falling over a bin see of it (the rows of the fit).
    """
    values = corpus.values
    out = np.empty((values.shape[0], valid.size), dtype=np.float32)
    inside = None
    for m in range(values.shape[0]):  # one material at a time: memory = the output
        t = np.asarray(values[m, channel])
        if cell_mean:
            if inside is None:
                inside = np.zeros(t.size, dtype=bool)
                inside[valid] = True
                inside = inside.reshape(t.shape)
            t = cell_means(np.where(inside, t, np.nan))
        out[m] = t.reshape(-1)[valid]
    return out


def tables_at(
    corpus: Any,
    channel: int,
    tables: np.ndarray,
    layout: Layout,
    columns: np.ndarray,
    positions: np.ndarray,
) -> np.ndarray:
    """``tables`` with ``columns`` replaced by each table's field at the bins' sample positions.

    :func:`core.tabulate.field_at` at the valid columns ``columns`` only (the fit's rows): the
    mean of what pixels lying at ``positions`` within those bins see (shape (3, *grid.shape),
    :func:`core.acquisition.pixel_view.bin_positions`; NaN: the bin's centre).
    """
    grid = layout.grid
    index, weight = corner_weights(grid.shape, layout.valid[columns], positions)
    usable = grid.valid.reshape(-1)
    out = np.array(tables, dtype=np.float32, copy=True)
    for m in range(out.shape[0]):
        full = np.asarray(corpus.values[m, channel]).reshape(-1)
        f = blend_corners(full, index, weight, usable)
        out[m, columns] = np.where(np.isfinite(f), f, out[m, columns])
    return out


def with_peak_view(
    corpus: Any, channel: int, seen: np.ndarray, layout: Layout, peak: Any
) -> np.ndarray:
    """``seen`` with the columns of ``peak``'s bins replaced by what the pixels see there.

    ``peak`` is a :class:`core.acquisition.pixel_view.PeakView`: per bin near the peak, the
    table's field averaged over the area of each pixel that fell in it.
    """
    cols, inside = layout.columns(peak.bins)
    out = np.array(seen, dtype=np.float32, copy=True)
    f = peak_rows(corpus, channel, peak, inside)
    out[:, cols] = np.where(np.isfinite(f), f, out[:, cols])
    return out


def peak_rows(corpus: Any, channel: int, peak: Any, inside: np.ndarray) -> np.ndarray:
    """What the pixels near the peak see of each corpus table at ``peak.bins[inside]``, (M, n)
    (:meth:`core.acquisition.pixel_view.PeakView.apply`, a table at a time); NaN where no
    corner holds a value."""
    return np.stack(
        [
            peak.apply(np.asarray(corpus.values[m, channel]).reshape(-1), channel)[inside]
            for m in range(corpus.values.shape[0])
        ]
    )


def share_weights(layout: Layout, d: int, share: np.ndarray, footprint_weight: float) -> np.ndarray:
    """Weights of the rows standing for θd ``d``'s footprint: its footprint equation's weight
    (:meth:`Layout.group_weight`) shared in proportion to each row's part below the footprint."""
    return layout.group_weight(d, footprint_weight) * share / share.sum()


def peak_share(peak: Any, channel: int, layout: Layout) -> np.ndarray:
    """Per valid column, the part of ``peak``'s row for it on bins below the footprint."""
    grid = layout.grid
    below = np.zeros(grid.size)
    below[: layout.n_fp * grid.n_td * grid.n_pd] = 1.0  # θh is the slowest axis
    share_of_bin = peak.rows[channel] @ below
    out = np.zeros(layout.valid.size)
    cols, inside = layout.columns(peak.bins)
    out[cols] = share_of_bin[inside]
    return out


def fit_channel(
    tables: np.ndarray,
    y: np.ndarray,
    n: np.ndarray,
    layout: Layout,
    options: Options,
    *,
    seen: np.ndarray | None = None,
    peak_share: np.ndarray | None = None,
) -> tuple[np.ndarray, dict]:
    """One channel's estimate at every valid bin from its measured values.

    Parameters
    ----------
    tables : ndarray (M, n_valid)
        The corpus tables (this channel) at the valid bins: what the estimate is made of.
    y : ndarray (n_valid,)
        Measured values, NaN where not measured.
    n : ndarray (n_valid,)
        Samples per bin (0 where not measured).
    layout : Layout
    options : Options
    seen : ndarray (M, n_valid), keyword-only
        What a measurement sees of each table, the fit's rows (:func:`channel_tables` with
        ``cell_mean``); default ``tables``.
    peak_share : ndarray (n_valid,), keyword-only
        ``seen`` models what the pixels near the peak saw bin by bin (:func:`with_peak_view`),
        and this is the part of each bin's row that falls below the footprint (0 elsewhere):
        the bins whose pixels integrate the peak. They then stand for the footprint, each a row
        of its own sharing its θd's footprint weight in proportion, instead of one equation for
        the mean of the sub-footprint bins.

    Returns
    -------
    estimate : ndarray (n_valid,)
    info : dict
        ``rows`` (bins fitted), ``footprints`` (θd with a footprint equation).
    """
    rows_of = tables if seen is None else seen
    M = tables.shape[0]
    cw = layout.cw
    have = np.isfinite(y) & (n > 0)
    yv = np.where(have, y, 0.0)
    n_td = layout.grid.n_td
    Gd = np.zeros((n_td, M, M))
    hd = np.zeros((n_td, M))
    Gf = np.zeros((n_td, M, M))
    hf = np.zeros((n_td, M))
    Gp = np.zeros((n_td, M, M))  # the part of Gd from the peak's rows
    hp = np.zeros((n_td, M))
    mean_table = rows_of.mean(axis=0, dtype=np.float64)
    # For the prior's scale: rows and footprint means of the corpus mean.
    pm, py, pw = [], [], []
    rows = footprints = 0
    for d in range(n_td):
        s = layout.slices[d]
        s = s[have[s]]
        if s.size:
            w = count_weight(n[s]) * cw[s] ** 2
            A = rows_of[:, s].astype(np.float64)
            k = add_rows(Gd, Gp, layout, d, A, w, s)
            hd[d] = A @ (w * yv[s])
            hp[d] = A[:, k] @ (w[k] * yv[s[k]])
            rows += s.size
            pm.append(mean_table[s])
            py.append(yv[s])
            pw.append(w)
        g = layout.groups[d]
        if options.footprint_weight > 0 and g.size:
            seen = g[have[g]]
            if peak_share is not None:
                cols = np.concatenate([g, layout.slices[d]])
                cols = cols[have[cols] & (peak_share[cols] > 0)]
                if cols.size:
                    wr = share_weights(layout, d, peak_share[cols], options.footprint_weight)
                    A = rows_of[:, cols].astype(np.float64)
                    Gf[d] = (A * wr) @ A.T
                    hf[d] = A @ (wr * yv[cols])
                    footprints += 1
                    pm.append(mean_table[cols])
                    py.append(yv[cols])
                    pw.append(wr)
            elif seen.size:
                mu = float(np.sum(n[seen] * yv[seen]) / np.sum(n[seen]))
                r = rows_of[:, g].astype(np.float64) @ layout.group_w[d]
                wg = layout.group_weight(d, options.footprint_weight)
                Gf[d] = wg * np.outer(r, r)
                hf[d] = wg * r * mu
                footprints += 1
                pm.append([float(mean_table[g] @ layout.group_w[d])])
                py.append([mu])
                pw.append([wg])
    s = prior_scale(np.concatenate(pm), np.concatenate(py), np.concatenate(pw)) if pm else 1.0
    prior = np.full(M, s / M)
    coefs = solve(Gd, hd, Gf, hf, layout.td_deg, prior, options, **peak_part(layout, Gp, hp))
    return estimate(tables, layout, *coefs), {"rows": rows, "footprints": footprints}


def peak_part(layout: Layout, Gp: np.ndarray, hp: np.ndarray) -> dict:
    """:func:`solve`'s ``peak_grams`` and ``peak_rhs`` when the layout has a peak above the
    footprint (none: the peak fits take the whole slices, as before there was one)."""
    return {"peak_grams": Gp, "peak_rhs": hp} if layout.n_peak > layout.n_fp else {}


def estimate(
    tables: np.ndarray,
    layout: Layout,
    a_global: np.ndarray,
    a_local: np.ndarray | None,
    a_peak: np.ndarray | None,
) -> np.ndarray:
    """The table at every valid bin from :func:`solve`'s coefficients, (n_valid,) float64."""
    dt = tables.dtype  # a float64 vector times float32 tables would copy them to float64
    est = np.asarray(np.asarray(a_global, dtype=dt) @ tables, dtype=np.float64)
    for a, cols_of in ((a_local, layout.slices), (a_peak, layout.groups), (a_peak, layout.near)):
        if a is None:
            continue
        a = np.asarray(a, dtype=dt)
        for d, cols in enumerate(cols_of):
            if cols.size:
                est[cols] = a[d] @ tables[:, cols]
    return est


def fit(
    measured: TabulatedBrdf,
    corpus: Any,
    *,
    counts: Any = None,
    plan: Plan | None = None,
    options: Options | None = None,
    positions: np.ndarray | None = None,
    peak: Any = None,
) -> TabulatedBrdf:
    """:func:`fit_channel` for the three channels; see the module notes.

    Parameters
    ----------
    measured : TabulatedBrdf
        Values where measured, NaN elsewhere; bins below the footprint hold footprint means.
    corpus : Corpus
        On the measured table's grid.
    counts : array or None, keyword-only
        Samples per bin (grid.shape or (3, *grid.shape)); None: the plan's expected counts
        (a photo plan's), else 1 per measured bin.
    plan : Plan, keyword-only
    options : Options, keyword-only
        Default: the plan's footprint and the module constants.
    positions : ndarray (3, *grid.shape) or (3 channels, 3, *grid.shape), keyword-only
        Where within each bin its samples lie on average
        (:func:`core.acquisition.pixel_view.bin_positions`); with ``cell_mean_rows`` the rows are
        the tables' field there (:func:`tables_at`), not their cell means.
    peak : PeakView, keyword-only
        What the pixels near the peak saw of each bin
        (:func:`core.acquisition.pixel_view.peak_view`): the rows there
        (:func:`with_peak_view`), and each measured bin below the footprint a row of its own.
    """
    grid = measured.grid
    if corpus is None:
        raise ConfigError(f"{NAME} needs a corpus (--corpus DIR)")
    if corpus.grid != grid:
        raise ConfigError(f"the corpus is on a {corpus.grid} grid, the measurement on {grid}")
    options = options or Options.of_plan(plan)
    layout = Layout.of(grid, options)
    n_all = sample_counts(measured, counts, plan)
    values = measured.values.reshape(3, -1)
    out = np.full((3, grid.size), np.nan)
    info = []
    for c in range(3):
        tables = channel_tables(corpus, c, layout.valid)
        y = values[c, layout.valid]
        seen = None
        if options.cell_mean_rows and positions is None:
            seen = channel_tables(corpus, c, layout.valid, cell_mean=True)
        elif options.cell_mean_rows:  # the rows: measured bins and the footprint groups
            rows = np.flatnonzero((np.isfinite(y) & ~layout.sub) | layout.sub)
            at = positions[c] if positions.ndim == 5 else positions  # per channel or not
            seen = tables_at(corpus, c, tables, layout, rows, at)
        share = None
        if peak is not None and peak.bins.size:
            seen = with_peak_view(corpus, c, tables if seen is None else seen, layout, peak)
            share = peak_share(peak, c, layout)
        est, i = fit_channel(
            tables, y, n_all[c, layout.valid], layout, options, seen=seen, peak_share=share
        )
        out[c, layout.valid] = est
        if share is not None and options.peak_correction:
            out[c] = correct_peak(
                out[c], values[c, peak.bins], n_all[c, peak.bins], peak, c, layout
            )
        info.append(i)
    meta = {
        "footprint_theta_h_deg": math.degrees(options.footprint_theta_h),
        "footprint_bins": layout.n_fp,
        "rows": int(sum(i["rows"] for i in info)),
        "footprint_equations": int(sum(i["footprints"] for i in info)),
        "corpus_identity": getattr(corpus, "identity", None),
    }
    return TabulatedBrdf(out.reshape(3, *grid.shape), name=measured.name, meta=meta)


def correct_peak(
    values: np.ndarray,
    y: np.ndarray,
    n: np.ndarray,
    peak: Any,
    channel: int,
    layout: Layout,
    *,
    smooth: float = PEAK_SMOOTH,
    pull: float = PEAK_PULL,
) -> np.ndarray:
    """The estimate's peak scaled θd by θd so that the pixels' view of it is what they measured.

    A combination of corpus tables has a peak only as sharp as theirs: at a θd the photos
    measured, what the pixels see of the fitted peak can miss what they saw by 5–15 % (a
    sharp lobe, specular-orange-phenolic). For each θd slice with at least
    :data:`PEAK_MIN_ROWS` measured bins in the view, factors r (one per θh bin of the peak,
    ``layout.n_peak``) minimise the relative misfit of the view of the scaled peak plus a
    smoothness of r along θh (second differences, r = 1 on the two bins past the peak) and a
    pull towards 1, both relative to the rows' weight; r within :data:`PEAK_FACTOR`. Between
    the slices log r is interpolated linearly in θd, and held beyond them.

    Parameters
    ----------
    values : ndarray (grid.size,)
        One channel of the estimate, NaN where invalid.
    y, n : ndarray (len(peak.bins),)
        What was measured at ``peak.bins`` (NaN: nothing) and its samples.
    peak : PeakView
    channel : int
    layout : Layout
    smooth, pull : float, keyword-only
        ≥ 0.

    Returns
    -------
    ndarray (grid.size,)
        ``values`` with the peak's bins (θh index < ``layout.n_peak``) scaled.
    """
    grid, P = layout.grid, layout.n_peak
    per_th = grid.n_td * grid.n_pd  # θh is the slowest axis: θh bin h is one block of bins
    e = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0)
    rows = peak.rows[channel]
    # B[:, h]: the view of the estimate's θh bin h alone; rest: of the bins past the peak
    blocks = sparse.csr_matrix(
        (e[: P * per_th], (np.arange(P * per_th), np.repeat(np.arange(P), per_th))),
        shape=(grid.size, P),
    )
    B = (rows @ blocks).toarray()
    rest = rows @ e - B.sum(axis=1)
    td = grid.unravel(peak.bins)[1]
    ok = np.isfinite(y) & (n > 0) & (y > 0)
    D = np.zeros((P, P + 2))  # second differences of (r, 1, 1)
    for i in range(P):
        D[i, i : i + 3] = (1.0, -2.0, 1.0)
    log_r = np.full((grid.n_td, P), np.nan)
    for d in np.unique(td[ok]):
        k = ok & (td == d)
        if np.count_nonzero(k) < PEAK_MIN_ROWS:
            continue
        sw = np.sqrt(count_weight(n[k])) / y[k]  # relative residuals, weighted by count
        A = B[k] * sw[:, None]
        b = (y[k] - rest[k]) * sw
        scale = math.sqrt(float(np.sum(A * A)) / P)
        if not scale > 0:
            continue
        ls, lp = math.sqrt(smooth) * scale, math.sqrt(pull) * scale
        lhs = np.vstack([A, ls * D[:, :P], lp * np.eye(P)])
        rhs = np.concatenate([b, -ls * D[:, P:].sum(axis=1), np.full(P, lp)])
        log_r[d] = np.log(lsq_linear(lhs, rhs, bounds=PEAK_FACTOR).x)
    have = np.flatnonzero(np.isfinite(log_r[:, 0]))
    out = np.array(values, dtype=np.float64, copy=True)
    if not have.size:
        return out
    factor = np.stack(
        [np.interp(np.arange(grid.n_td), have, log_r[have, h]) for h in range(P)], axis=1
    )
    out[: P * per_th].reshape(P, grid.n_td, grid.n_pd)[...] *= np.exp(factor.T)[:, :, None]
    return out


@method(NAME)
def footprint_fit_method(
    measured: TabulatedBrdf,
    *,
    plan: Plan | None = None,
    corpus: Any = None,
    counts: Any = None,
    footprint_theta_h_deg: float | None = None,
    footprint_weight: float | None = None,
    window_deg: float | None = None,
    peak_window_deg: float | None = None,
    peak_theta_h_deg: float | None = None,
    gap_windows: float | None = None,
    peak_correction: bool | None = None,
    positions: np.ndarray | None = None,
    peak: Any = None,
    **_: Any,
) -> TabulatedBrdf:
    """The ``footprint-fit`` method: :func:`fit` with the plan's footprint and settings.

    Each keyword, when given, overrides the plan's (``footprint_theta_h_deg`` in degrees; 0:
    every bin is a bin value).
    """
    theta = None if footprint_theta_h_deg is None else math.radians(float(footprint_theta_h_deg))
    opts = Options.of_plan(
        plan,
        footprint_theta_h=theta,
        footprint_weight=footprint_weight,
        window_deg=window_deg,
        peak_window_deg=peak_window_deg,
        peak_theta_h_deg=peak_theta_h_deg,
        gap_windows=gap_windows,
        peak_correction=peak_correction,
    )
    return fit(
        measured, corpus, counts=counts, plan=plan, options=opts, positions=positions, peak=peak
    )
