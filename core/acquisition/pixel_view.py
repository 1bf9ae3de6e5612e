"""What a photo's pixels see of a BRDF table: where they lie in their bins, and near the peak,
what they integrate.

A bin's measured value is the mean over the pixels that fall in it of what each pixel
collected: the radiance over the pixel's area, divided by the irradiance at its centre. Where
the BRDF is smooth on the scale of a pixel that is the table's trilinear field at the pixel's
centre, and :func:`bin_positions` (the pixels' mean position
within each bin) models it. Near the specular peak it is not: on a sphere R binned pixels in
radius the normal turns ~1/R radians a pixel, so the first θh bins are narrower than a pixel
and the pixel at the mirror point integrates the whole peak. There the table's field must be
averaged over each pixel's area.

:func:`peak_view` does that, once per session: for every bin below ``max_theta_h_deg`` that a
photo's pixels fall in, the weights of the table's bins in what those pixels see, as a sparse
row. Each pixel's area is ``samples`` × ``samples`` stratified rays per photosite; a channel
takes the photosites of its colour in the 2×2 Bayer block the binning averages
(:func:`core.acquisition.hdr.bin_rgb`), each ray's field weighted by its irradiance over the
centre's. A light of finite size (``LightArm.diameter``) blurs the peak as the pixel's area
does: every ray is traced to each of the light's points
(:meth:`core.acquisition.bench.LightArm.light_points`), and the pixel sees their mean.
Applied to a table (:meth:`PeakView.apply`) it gives what the pixels measure of it: the rows
footprint-fit fits near the peak, and what the ideal of a photo plan samples there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import sparse

from core.acquisition.bench import Bench, light_terms, local_directions, ray_hits, sphere_pixels
from core.acquisition.binning import SITES, BinningOptions, SphereGeometry, bayer_block, map_pixels
from core.acquisition.hdr import binned_camera
from core.acquisition.sphere_render import subpixel_offsets
from core.coords import half_diff
from core.grid import PEAK_THETA_H_DEG, Grid

#: Rays per photosite along each axis.
SAMPLES = 3


@dataclass(frozen=True)
class PeakView:
    """What the pixels near the peak see of a table, bin by bin.

    Attributes
    ----------
    grid : Grid
    theta_h_bins : int
        The θh bins modelled, from 0 (:func:`peak_bins`).
    bins : ndarray of int64, (n,)
        Flat bins (within a channel) that pixels fall in, ascending.
    pixels : ndarray of int64, (n,)
        Pixels over all photos in each.
    rows : tuple of three scipy.sparse.csr_matrix, (n, grid.size)
        Per channel, each bin's weights of the table's bins; a row sums to ~1 (less where a
        ray leaves the sphere or its light).
    """

    grid: Grid
    theta_h_bins: int
    bins: np.ndarray
    pixels: np.ndarray
    rows: tuple[sparse.csr_matrix, sparse.csr_matrix, sparse.csr_matrix]

    @cached_property
    def row_sums(self) -> np.ndarray:
        """(3, n): each row's total weight (what a constant table of 1 reads)."""
        return np.stack([np.asarray(a.sum(axis=1)).ravel() for a in self.rows])

    def apply(self, values: np.ndarray, channel: int) -> np.ndarray:
        """What the pixels measure of a table's channel at :attr:`bins`.

        Parameters
        ----------
        values : ndarray, shape (grid.size,) or (M, grid.size)
            One channel of one table (or of M), NaN where unmeasured (left out, the rest
            renormalised, as a trilinear lookup does).
        channel : int

        Returns
        -------
        ndarray, shape (n,) or (M, n), float64; NaN where no weight falls on a value.
        """
        v = np.asarray(values, dtype=np.float64)
        ok = np.isfinite(v)
        a = self.rows[channel]
        num = (a @ np.where(ok, v, 0.0).T).T
        den = (a @ ok.T.astype(np.float64)).T
        total = self.row_sums[channel]
        with np.errstate(invalid="ignore", divide="ignore"):
            # renormalised over the corners that hold a value, kept at the row's own sum
            return np.where(den > 0, num / den * total, np.nan)


def _site_colours(cfa: str | None) -> np.ndarray:
    """The colour of each of :data:`~core.acquisition.binning.SITES` (−1: every colour)."""
    return bayer_block(cfa) if cfa is not None else np.full(4, -1)


def peak_bins(grid: Grid, max_theta_h_deg: float = PEAK_THETA_H_DEG) -> int:
    """How many θh bins (from 0) :func:`peak_view` models: those with lower edge below it."""
    return grid.theta_h_bins_below(math.radians(max_theta_h_deg))


def peak_view(
    bench: Bench,
    grid: Grid,
    angles_deg: Sequence[float],
    *,
    options: BinningOptions | None = None,
    cfa: str | None = None,
    samples: int = SAMPLES,
    max_theta_h_deg: float = PEAK_THETA_H_DEG,
) -> PeakView:
    """What the pixels near the peak see of a table, over photos at ``angles_deg``.

    Parameters
    ----------
    bench : Bench
        Full-resolution geometry (the scan's: calibrated when the session is).
    grid : Grid
    angles_deg : sequence of float
    options : BinningOptions, keyword-only
        The scan's (which pixels make samples).
    cfa : str, keyword-only
        The raw's Bayer pattern, a key of :data:`core.acquisition.binning.BAYER`; default the
        binning's (``options.cfa``); None: every channel sees the whole binned pixel.
    samples : int, keyword-only
        Rays per photosite along each axis.
    max_theta_h_deg : float, keyword-only
        The bins modelled: lower θh edge below it (:func:`peak_bins`).

    Returns
    -------
    PeakView
    """
    options = options or BinningOptions()
    colour_of_site = _site_colours(cfa or options.cfa)
    n_peak = peak_bins(grid, max_theta_h_deg)
    per_th = grid.n_td * grid.n_pd
    binned = binned_camera(bench.camera)
    geometry = SphereGeometry(Bench(binned, bench.sphere, bench.arm), options=options)
    offsets = subpixel_offsets(samples)
    # each photosite of the binned pixel's 2×2 block, then the rays within it, in raw pixels
    raw_offsets = (SITES[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    # every ray with every point of the light (one for a point light): the mean over them is
    # what a pixel collects from a light of that extent, each point an equal part of it
    ray_colour = np.tile(np.repeat(colour_of_site, len(offsets)), bench.arm.n_light_points)
    channel_rays = [(ray_colour == c) | (ray_colour < 0) for c in range(3)]
    per_channel: list[list[sparse.csr_matrix]] = [[], [], []]
    row_bins: list[np.ndarray] = []
    for a in angles_deg:
        light = bench.arm.light_position(float(a))
        pb = map_pixels(geometry, light, grid)
        near = np.flatnonzero(pb.bins < n_peak * per_th)
        if not near.size:
            continue
        bins, e_centre = pb.bins[near], pb.irradiance[near].astype(np.float64)
        col, row = geometry.pixels[pb.pixel[near]].T
        # raw coordinate of binned pixel c's first photosite is 2c (its centre 2c + 0.5)
        uv = (np.stack([2 * col, 2 * row], axis=1)[:, None, :] + raw_offsets[None]).reshape(-1, 2)
        hit, points, normals = ray_hits(bench.camera, bench.sphere, uv)
        # The binning divides each colour by its photosites' irradiance when it knows the
        # pattern (BinningOptions.cfa): the centre's times the gain it applies.
        gains = geometry.colour_gains(light, pb.pixel[near])
        gains = gains if gains is not None else np.ones((near.size, 3))
        parts = [
            _ray_weights(grid, hit, points, normals, p, bench.camera.centre, e_centre)
            for p in bench.arm.light_points(float(a))
        ]
        corners = np.concatenate([c for c, _ in parts], axis=2)  # (8, pixel, light · ray)
        weights = np.concatenate([w for _, w in parts], axis=2)
        row_bins.append(bins)
        for c, rays in enumerate(channel_rays):
            # the mean over the channel's rays
            w = weights[:, :, rays] * (gains[:, c] / rays.sum())[None, :, None]
            r = np.broadcast_to(np.arange(near.size)[None, :, None], w.shape)
            m = sparse.csr_matrix(
                (w.ravel(), (r.ravel(), corners[:, :, rays].ravel())),
                shape=(near.size, grid.size),
            )
            per_channel[c].append(m)
    if not row_bins:
        empty = sparse.csr_matrix((0, grid.size))
        none = np.zeros(0, np.int64)
        return PeakView(grid, n_peak, none, none, (empty,) * 3)
    all_bins = np.concatenate(row_bins)
    bins, which, counts = np.unique(all_bins, return_inverse=True, return_counts=True)
    # pixel rows → bin rows: the mean over a bin's pixels
    to_bins = sparse.csr_matrix(
        (1.0 / counts[which], (which, np.arange(all_bins.size))), shape=(bins.size, all_bins.size)
    )
    rows = tuple((to_bins @ sparse.vstack(per_channel[c]).tocsr()).tocsr() for c in range(3))
    return PeakView(grid, n_peak, bins.astype(np.int64), counts.astype(np.int64), rows)  # type: ignore[arg-type]


def _ray_weights(
    grid: Grid,
    hit: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    light: np.ndarray,
    camera_centre: np.ndarray,
    e_centre: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Each ray's trilinear corners and weights under a point light at ``light``: (8, pixels,
    rays) each, the weights times the ray's irradiance over its pixel centre's (``e_centre``)."""
    n_pix = e_centre.size
    wi, wo = local_directions(points, normals, light, camera_centre)
    e = light_terms(points, normals, light).irradiance
    lit = (e > 0) & (wo[:, 2] > 0)
    ratio = np.zeros(hit.size)
    ratio[np.flatnonzero(hit)[lit]] = e[lit]
    ratio = ratio.reshape(n_pix, -1) / e_centre[:, None]
    th, _, td, pd = half_diff(wi, wo)
    corners = np.zeros((8, hit.size), dtype=np.int64)
    weights = np.zeros((8, hit.size))
    corners[:, hit], weights[:, hit] = grid.trilinear_corners(th, td, pd)
    return corners.reshape(8, n_pix, -1), weights.reshape(8, n_pix, -1) * ratio[None]


def bin_positions(
    bench: Bench,
    grid: Grid,
    angles_deg: Sequence[float],
    *,
    options: BinningOptions | None = None,
    cfa: str | None = None,
) -> np.ndarray:
    """Where within its bin, on average, each bin's pixels lie over photos at ``angles_deg``.

    A photo's θd spans only a couple of degrees across the sphere, so a bin near the edge of that
    span is seen on one side: at θd 60–79° the photos-20 plan of ``--rig sim`` puts its pixels at
    0.85 of a bin on average, not 0.5. Where the BRDF is steep (towards grazing, towards the
    peak) their mean is then well off the bin's cell mean: +2.4 % at θd 60–70°, +7.6 % at
    75–79° for gold-paint; the field at the pixels' mean position leaves +0.0 % and +1.3 %
    (``docs/photo-plans.md``). The pixels are the binned camera's with cos θi and cos θo above
    ``min_cos`` (the light's housing is not masked: a few pixels more than the scan bins).

    A binned pixel takes each colour from its own photosites (:func:`core.acquisition.hdr.bin_rgb`):
    red and blue a quarter of a binned pixel off its centre, in opposite directions. Towards
    grazing that is ±1.4 % (median) in red and blue on alum-bronze at θd 75–79°. With ``cfa``
    each channel's positions are those of its photosites.

    Parameters
    ----------
    bench : Bench
        Full-resolution geometry (the scan's: calibrated when the session is).
    grid : Grid
    angles_deg : sequence of float
    options : BinningOptions, keyword-only
    cfa : str, keyword-only
        The raw's Bayer pattern (a key of :data:`core.acquisition.binning.BAYER`); default the
        binning's (``options.cfa``); None: every channel at the binned pixel's centre.

    Returns
    -------
    ndarray, shape (3, n_th, n_td, n_pd), or (3 channels, 3, n_th, n_td, n_pd) with ``cfa``;
    float32
        The mean offset in [0, 1] along θh (square-root index space), θd and φd of the bin the
        binned pixel's centre falls in; NaN where no pixel falls (:func:`core.tabulate.field_at`
        takes it as the bin's centre).
    """
    options = options or BinningOptions()
    cfa = cfa or options.cfa
    cam = binned_camera(bench.camera)
    hits = sphere_pixels(cam, bench.sphere)
    # Each channel's photosites: raw coordinate 2c + (dx, dy) for binned pixel c.
    sites: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = []
    if cfa is not None:
        colour_of_site = _site_colours(cfa)
        corner = 2.0 * hits.pixels
        for c in range(3):
            sites.append([])
            for k in np.flatnonzero(colour_of_site == c):
                sites[c].append(ray_hits(bench.camera, bench.sphere, corner + SITES[k]))
    n_out = 3 if cfa is not None else 1
    sums = np.zeros((n_out, 3, grid.size))
    n = np.zeros((n_out, grid.size))
    for a in angles_deg:
        light = bench.arm.light_position(float(a))
        wi, wo = local_directions(hits.points, hits.normals, light, cam.centre)
        ok = (wi[:, 2] > options.min_cos) & (wo[:, 2] > options.min_cos)
        if not ok.any():
            continue
        th, _, td, pd = half_diff(wi[ok], wo[ok])
        index = grid.index(th, td, pd)
        flat = grid.flat_index(*index)
        if cfa is None:
            n[0] += np.bincount(flat, minlength=grid.size)
            for axis, (x, i) in enumerate(zip(grid.index_args(th, td, pd), index, strict=True)):
                sums[0, axis] += np.bincount(flat, weights=x - i, minlength=grid.size)
            continue
        rows = np.flatnonzero(ok)
        for c in range(3):
            offset = np.zeros((3, rows.size))
            got = np.ones(rows.size, dtype=bool)
            for hit, points, normals in sites[c]:
                at = np.cumsum(hit) - 1  # row of each pixel among the hits
                good = hit[rows]
                got &= good
                wi_s, wo_s = local_directions(
                    points[at[rows[good]]], normals[at[rows[good]]], light, cam.centre
                )
                th_s, _, td_s, pd_s = half_diff(wi_s, wo_s)
                args = grid.index_args(th_s, td_s, pd_s)
                for axis in range(3):
                    d = np.zeros(rows.size)
                    d[good] = args[axis] - index[axis][good]
                    if axis == 2:  # φd wraps
                        d = (d + grid.n_pd / 2) % grid.n_pd - grid.n_pd / 2
                    offset[axis] += d / len(sites[c])
            n[c] += np.bincount(flat[got], minlength=grid.size)
            for axis in range(3):
                sums[c, axis] += np.bincount(
                    flat[got], weights=np.clip(offset[axis][got], 0.0, 1.0), minlength=grid.size
                )
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(n[:, None] > 0, sums / n[:, None], np.nan)
    shape = (3, *grid.shape) if cfa is None else (3, 3, *grid.shape)
    return out.reshape(shape).astype(np.float32)


def what_pixels_see(
    bench: Bench,
    grid: Grid,
    angles_deg: Sequence[float],
    *,
    options: BinningOptions | None = None,
    cfa: str | None = None,
) -> dict[str, object]:
    """:func:`bin_positions` and :func:`peak_view` of photos at ``angles_deg``, as the keywords
    ``positions`` and ``peak`` that footprint-fit and the ideal of a photo plan take."""
    return {
        "positions": bin_positions(bench, grid, angles_deg, options=options, cfa=cfa),
        "peak": peak_view(bench, grid, angles_deg, options=options, cfa=cfa),
    }
