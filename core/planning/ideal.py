"""The ideal of a photo plan: what its photos would measure of a known BRDF, had the rig no
error but the noise of its samples.

- The pixels that fall over a bin see the BRDF averaged over it, and between its tabulation
  positions (the bins' lower edges) a BRDF table is the field its trilinear lookup draws: so
  what a photo sees of a bin is that field's mean over the bin (:func:`core.tabulate.cell_means`),
  not the value at its lower edge. On the simulated rig, which renders a table that way, the
  measured bins of gold-paint sit +6.6 % (median) above their lower-edge values at θd 70–79°,
  where the Fresnel rise is steep (``docs/photo-plans.md``).
- Every bin the photos see at or above the footprint (:mod:`core.planning.footprint`) with at
  least ``min_samples`` samples gets that mean times (1 + σₙ·ε), ε standard normal per
  bin and channel, σₙ = ``noise``·t(n)/√n: the noise of the 25 %-trimmed mean of n samples of
  relative noise ``noise`` each (t = 1 below 4 samples, where the trim drops nothing, else
  1.1 — the midmean's asymptotic efficiency on Gaussian samples is ~0.83).
- Below the footprint the pixels see the peak averaged: for each θd a photo's mirror point
  lies at, every valid sub-footprint bin of that θd holds the field's solid-angle mean over
  θh below the footprint (the last bin by its part below), with the noise of one pixel per
  photo that sees it (σ/√photos), one draw for the group. The bins' own values are not used.
- With a :class:`core.acquisition.pixel_view.PeakView` of the plan's photos, the bins near
  the peak it holds get instead what the pixels there see of the truth (the field averaged over
  each pixel's area, :meth:`~core.acquisition.pixel_view.PeakView.apply`), with the noise of
  their pixel counts; below the footprint only those bins are measured, as on the rig.
- Everything else is NaN (unmeasured).

The counts returned (samples per bin, 1 at footprint bins) are the weights the reconstruction
takes (``core.reconstruction.footprint_fit``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.planning.photo_plan import PhotoPlan
from core.reconstruction.footprint_fit import footprint_bins, footprint_solid_angle
from core.tabulate import cell_means, field_at

#: Per-sample relative noise of ``evaluate`` with a photo plan when ``--noise`` is not given.
DEFAULT_NOISE = 0.02
#: Standard deviation of the 25 %-trimmed mean relative to the plain mean (n ≥ 4).
TRIM_FACTOR = 1.1


def trimmed_noise(noise: float, n: np.ndarray) -> np.ndarray:
    """Relative standard deviation of the trimmed mean of ``n`` samples of relative noise σ."""
    n = np.asarray(n, dtype=np.float64)
    t = np.where(n >= 4, TRIM_FACTOR, 1.0)
    return noise * t / np.sqrt(np.maximum(n, 1.0))


def ideal(
    truth: TabulatedBrdf,
    plan: PhotoPlan,
    *,
    noise: float = DEFAULT_NOISE,
    rng: np.random.Generator | None = None,
    min_samples: int | None = None,
    positions: np.ndarray | None = None,
    peak: Any = None,
) -> tuple[TabulatedBrdf, np.ndarray]:
    """What ``plan``'s photos measure of ``truth`` (see the module notes).

    Parameters
    ----------
    truth : TabulatedBrdf
        On the plan's grid.
    plan : PhotoPlan
    noise : float, keyword-only
        Relative noise of one sample (≥ 0).
    rng : numpy Generator, keyword-only
        Needed when ``noise > 0``.
    min_samples : int, keyword-only
        Least samples a bin needs to count as measured (default the plan's).
    positions : ndarray (3, *grid.shape), keyword-only
        Where within each bin the photos' pixels lie
        (:func:`core.acquisition.pixel_view.bin_positions`): each bin then holds the truth's
        field there (:func:`core.tabulate.field_at`); None: its cell mean.
    peak : PeakView, keyword-only
        What the photos' pixels near the peak see (:func:`core.acquisition.pixel_view.peak_view`);
        None: footprint means below the footprint, as above.

    Returns
    -------
    measured : TabulatedBrdf
        NaN where not measured.
    counts : ndarray (grid.size,)
        Samples per bin (0 where not measured).
    """
    grid = truth.grid
    if plan.grid != grid:
        raise ConfigError(f"plan {plan.name} is on a {plan.grid} grid, the BRDF on {grid}")
    if not (math.isfinite(noise) and noise >= 0):
        raise ConfigError(f"noise is a relative standard deviation ≥ 0, not {noise:g}")
    if noise > 0 and rng is None:
        raise ValueError("noise needs an rng")
    least = int(plan.meta.get("min_samples", 1) if min_samples is None else min_samples)
    theta_fp = plan.footprint_theta_h()
    n_fp = footprint_bins(grid, theta_fp)
    n = plan.total_counts().astype(np.float64)
    valid = grid.valid.ravel()
    i_th, i_td, _ = grid.unravel(np.arange(grid.size))
    field = cell_means(truth.values) if positions is None else field_at(truth.values, positions)
    truth_flat = np.where(np.isfinite(truth.values), field, np.nan)
    truth_flat = truth_flat.reshape(3, -1)
    take = valid & (n >= max(least, 1)) & (i_th >= n_fp)
    values = np.full((3, grid.size), np.nan)
    counts = np.zeros(grid.size)
    idx = np.flatnonzero(take)
    v = truth_flat[:, idx]
    if noise > 0:
        v = v * (1.0 + trimmed_noise(noise, n[idx]) * rng.standard_normal(v.shape))
    values[:, idx] = v
    counts[idx] = n[idx]
    if peak is not None and peak.bins.size:
        # near the peak, what the pixels saw of each bin they fell in, and nothing else
        near = i_th < peak.theta_h_bins
        values[:, near] = np.nan
        counts[near] = 0.0
        flat = truth.values.reshape(3, -1)
        v = np.stack([peak.apply(flat[c], c) for c in range(3)])
        if noise > 0:
            v = v * (1.0 + trimmed_noise(noise, peak.pixels) * rng.standard_normal(v.shape))
        values[:, peak.bins] = v
        counts[peak.bins] = peak.pixels
    elif n_fp:
        sa = footprint_solid_angle(grid, theta_fp)
        photos = plan.footprint_theta_d[plan.footprint_theta_d >= 0]
        for d, k in zip(*np.unique(photos, return_counts=True), strict=True):
            group = np.flatnonzero(valid & (i_th < n_fp) & (i_td == d))
            if not group.size:
                continue
            w = sa[i_th[group]]
            t = truth_flat[:, group]
            ok = np.isfinite(t)
            wsum = np.sum(np.where(ok, w, 0.0), axis=1)
            mu = np.where(wsum > 0, np.sum(np.where(ok, t * w, 0.0), axis=1), np.nan)
            mu = mu / np.where(wsum > 0, wsum, 1.0)
            if noise > 0:
                mu = mu * (1.0 + noise / math.sqrt(k) * rng.standard_normal(3))
            values[:, group] = mu[:, None]
            counts[group] = 1.0
    values = np.where(np.isfinite(truth_flat), values, np.nan)
    meta = {"plan": plan.name, "noise": noise, "ideal": True}
    return TabulatedBrdf(values.reshape(3, *grid.shape), name=truth.name, meta=meta), counts
