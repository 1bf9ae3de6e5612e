"""Sphere pixels to BRDF samples in (θh, θd, φd) bins, running accumulators, trimmed means.

Mapping
-------
Every pixel whose ray hits the sphere has a fixed surface point, normal ``n`` and view
direction ``wo``; only the light moves. Per arm angle the half/diff angles follow from
dot products in world coordinates, with no per-pixel tangent frame:

- ``c = wi·wo``; ``θd = arccos(sqrt((1 + c)/2))`` (half the angle between wi and wo);
- ``s = wi + wo``; ``θh = atan2(|n × s|, n·s)`` (accurate near the specular peak, where
  the first MERL θh bin is only 0.01° wide);
- ``φd = atan2(wi·(n × wo), cos θd·(n·wo − n·wi))``, the azimuth of wi about the half
  vector measured from the plane of n and h, which is what MERL's rotations give
  (Binet–Cauchy turns the triple products into these dot products; both arguments carry
  the same positive factor ``1/(|s| sin θh)``).

The bins equal :func:`core.coords.half_diff`'s except within rounding of a bin edge
(float32 arithmetic) and at θh = 0 exactly, where φd is undefined and the reference
reader's choice depends on the tangent frame. BRDF value: ``f = L / (E·k)`` with the
near-field irradiance ``E = cos θi/d²`` (unit intensity) and the scale ``k`` from
:mod:`core.radiometry`.

Pixels used: light and view both more than ``min_cos`` above the horizon (grazing pixels
mix sphere and background and carry the largest errors), not hidden by the light's housing,
finite radiance (not saturated).

Final value
-----------
The paper's robust estimate: per bin and channel, sort the samples, drop the lowest and
the highest ``floor(0.25·n)`` and average the rest (``scipy.stats.trim_mean(x, 0.25)``).
Sessions keep every sample (bin, RGB) per arm angle so this is exact, and the running
:class:`Accumulator` (count, sum, sum of squares) serves the live preview.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .grid import HALF_PI, Grid
from .radiometry import Calibration, scale_from_reference
from .rig import Bench, sphere_pixels

#: Pixels processed at a time: keeps the float32 temporaries in the CPU's cache.
CHUNK = 32768

#: The paper's trimming: drop this fraction of samples at each end of a bin.
TRIM = 0.25


@dataclass(frozen=True)
class BinningOptions:
    """Which pixels make samples.

    Attributes
    ----------
    min_cos : float
        Minimum cos θi and cos θo (0.2: 78°). Near the outline and the terminator the
        radiance changes within a pixel, and a 2×2-binned pixel takes its colours from
        photosites one raw pixel apart: on the simulated rig's 200-pixel sphere 0.05 left
        4 % of the bins more than 3 % off for a Lambertian sample, 0.2 leaves 0.2 %.
    light_radius_mm : float
        Radius of the light's housing: pixels whose line of sight passes within this
        distance of the light are hidden (the light stands in front of the camera at
        small arm angles). 0 disables the test.
    """

    min_cos: float = 0.2
    light_radius_mm: float = 30.0


class SphereGeometry:
    """Per-pixel quantities of the sphere that do not depend on the light.

    Parameters
    ----------
    bench : Bench
        Its camera must be the pixel grid of the HDR images (see
        :func:`core.hdr.binned_camera`).
    options : BinningOptions, keyword-only

    Attributes
    ----------
    pixels : ndarray, shape (N, 2), int
        ``(col, row)`` of the usable pixels (cos θo above ``min_cos``).
    flat : ndarray, shape (N,), int64
        ``row·width + col``: index into a flattened image.
    """

    def __init__(self, bench: Bench, *, options: BinningOptions | None = None) -> None:
        self.bench = bench
        self.options = options or BinningOptions()
        cam = bench.camera
        hits = sphere_pixels(cam, bench.sphere)
        centre = bench.sphere.centre
        wo = cam.centre - hits.points
        wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        cos_o = np.sum(wo * hits.normals, axis=1)
        keep = cos_o > self.options.min_cos
        self.pixels = hits.pixels[keep]
        self.flat = self.pixels[:, 1].astype(np.int64) * cam.width + self.pixels[:, 0]
        n = hits.normals[keep]
        wo = wo[keep]
        f32 = np.float32
        # Structure of arrays, relative to the sphere centre: small numbers keep float32 exact
        # to ~1e-6 mm, far below a pixel's footprint.
        self._p = np.ascontiguousarray((hits.points[keep] - centre).T, dtype=f32)
        self._n = np.ascontiguousarray(n.T, dtype=f32)
        self._wo = np.ascontiguousarray(wo.T, dtype=f32)
        self._m = np.ascontiguousarray(np.cross(n, wo).T, dtype=f32)
        self._cos_o = cos_o[keep].astype(f32)
        self._eye = cam.centre - centre

    def __len__(self) -> int:
        return len(self.flat)

    def hidden_by_light(self, light_position: np.ndarray) -> np.ndarray | None:
        """Bool (N,): the line of sight passes through the light's housing; None if no pixel."""
        r = self.options.light_radius_mm
        if r <= 0:
            return None
        light = np.asarray(light_position, dtype=np.float64) - self.bench.sphere.centre
        eye = self._eye
        to_light = light - eye
        dist_cam_sphere = np.linalg.norm(eye)
        # Cheap bound first: the housing's and the sphere's angular discs seen from the camera.
        cos_sep = -(to_light @ eye) / (np.linalg.norm(to_light) * dist_cam_sphere)
        sep = np.arccos(np.clip(cos_sep, -1.0, 1.0))
        reach = np.arcsin(min(1.0, self.bench.sphere.radius / dist_cam_sphere))
        reach += np.arcsin(min(1.0, r / max(np.linalg.norm(to_light), r)))
        if sep > reach:
            return None
        p = self._p.T.astype(np.float64)
        seg = p - eye  # camera → point
        t = np.clip((to_light @ seg.T) / np.sum(seg * seg, axis=1), 0.0, 1.0)
        closest = eye + t[:, None] * seg
        hidden = np.linalg.norm(closest - light, axis=1) < r
        return hidden if hidden.any() else None


class PixelBins(NamedTuple):
    """Where the usable pixels of one image fall.

    Attributes
    ----------
    pixel : ndarray, shape (M,), int64
        Index into :attr:`SphereGeometry.flat`.
    bins : ndarray, shape (M,), int64
        Flat bin index ``iφd + n_φd·(iθd + n_θd·iθh)``.
    irradiance : ndarray, shape (M,), float32
        ``cos θi/d²`` for unit intensity, 1/mm².
    """

    pixel: np.ndarray
    bins: np.ndarray
    irradiance: np.ndarray


def map_pixels(
    geometry: SphereGeometry, light_position: np.ndarray, grid: Grid, *, chunk: int = CHUNK
) -> PixelBins:
    """Bin index and irradiance of every usable pixel for a light position.

    Parameters
    ----------
    geometry : SphereGeometry
    light_position : ndarray, shape (3,)
        World mm.
    grid : Grid
    chunk : int, keyword-only

    Returns
    -------
    PixelBins
        Only pixels lit above ``min_cos`` and not hidden by the light.
    """
    light = (np.asarray(light_position, dtype=np.float64) - geometry.bench.sphere.centre).astype(
        np.float32
    )
    hidden = geometry.hidden_by_light(light_position)
    min_cos = np.float32(geometry.options.min_cos)
    k_th = np.float32(grid.n_th * grid.n_th / HALF_PI)
    k_td = np.float32(grid.n_td / HALF_PI)
    k_pd = np.float32(grid.n_pd / np.pi)
    one, half, pi = np.float32(1.0), np.float32(0.5), np.float32(np.pi)
    itype = np.int32 if grid.size < 2**31 else np.int64  # int32 arithmetic is faster
    n_all = len(geometry)
    res_pix = np.empty(n_all, dtype=np.int64)
    res_bin = np.empty(n_all, dtype=itype)
    res_e = np.empty(n_all, dtype=np.float32)
    filled = 0
    f32 = np.float32
    # Scratch buffers reused by every chunk (out= keeps the temporaries in cache).
    buf = np.empty((12, min(chunk, max(n_all, 1))), dtype=f32)
    ibuf = np.empty((2, buf.shape[1]), dtype=itype)
    bbuf = np.empty(buf.shape[1], dtype=bool)
    zero = f32(0.0)
    n_th1, n_td1, n_pd1 = itype(grid.n_th - 1), itype(grid.n_td - 1), itype(grid.n_pd - 1)
    n_td, n_pd = itype(grid.n_td), itype(grid.n_pd)
    for lo in range(0, n_all, chunk):
        sl = slice(lo, lo + chunk)
        px, py, pz = geometry._p[:, sl]
        nx, ny, nz = geometry._n[:, sl]
        m = px.size
        wx, wy, wz, d2, cos_i, t0, t1, t2, t3, t4, t5, t6 = (b[:m] for b in buf)
        # wi = normalize(L − P), keeping 1/d² for the irradiance.
        np.subtract(light[0], px, out=wx)
        np.subtract(light[1], py, out=wy)
        np.subtract(light[2], pz, out=wz)
        np.multiply(wx, wx, out=d2)
        np.multiply(wy, wy, out=t0)
        d2 += t0
        np.multiply(wz, wz, out=t0)
        d2 += t0
        np.sqrt(d2, out=t0)
        np.reciprocal(t0, out=t0)
        wx *= t0
        wy *= t0
        wz *= t0
        np.multiply(wx, nx, out=cos_i)
        np.multiply(wy, ny, out=t0)
        cos_i += t0
        np.multiply(wz, nz, out=t0)
        cos_i += t0
        use = cos_i > min_cos
        if hidden is not None:
            use &= ~hidden[sl]
        idx = np.flatnonzero(use)
        k = idx.size
        if k == 0:
            continue
        ox, oy, oz = geometry._wo[:, sl]
        mx, my, mz = geometry._m[:, sl]
        cos_o = geometry._cos_o[sl]
        if 2 * k < m:  # mostly unlit: compacting first is cheaper
            wx, wy, wz = wx[idx], wy[idx], wz[idx]
            nx, ny, nz = nx[idx], ny[idx], nz[idx]
            ox, oy, oz, mx, my, mz = ox[idx], oy[idx], oz[idx], mx[idx], my[idx], mz[idx]
            cos_i, cos_o, d2 = cos_i[idx], cos_o[idx], d2[idx]
            t0, t1, t2, t3, t4, t5, t6 = (t[:k] for t in (t0, t1, t2, t3, t4, t5, t6))
            ii, it = ibuf[0, :k], ibuf[1, :k]
            compact = True
        else:
            ii, it = ibuf[0, :m], ibuf[1, :m]
            compact = False
        c1 = t1
        np.multiply(wx, ox, out=c1)
        np.multiply(wy, oy, out=t0)
        c1 += t0
        np.multiply(wz, oz, out=t0)
        c1 += t0
        c1 += one  # 1 + wi·wo
        # |n × (wi + wo)| with n × wo precomputed: no cancellation near the peak.
        bx, by, bz = t2, t3, t4
        np.multiply(ny, wz, out=bx)
        np.multiply(nz, wy, out=t0)
        bx -= t0
        bx += mx
        np.multiply(nz, wx, out=by)
        np.multiply(nx, wz, out=t0)
        by -= t0
        by += my
        np.multiply(nx, wy, out=bz)
        np.multiply(ny, wx, out=t0)
        bz -= t0
        bz += mz
        bx *= bx
        by *= by
        bx += by
        bz *= bz
        bx += bz
        np.sqrt(bx, out=bx)
        np.add(cos_i, cos_o, out=t0)
        theta_h = np.arctan2(bx, t0, out=t5)
        c1 *= half
        np.sqrt(c1, out=c1)
        np.minimum(c1, one, out=c1)  # cos θd
        theta_d = np.arccos(c1, out=t6)
        y = t2
        np.multiply(wx, mx, out=y)
        np.multiply(wy, my, out=t0)
        y += t0
        np.multiply(wz, mz, out=t0)
        y += t0
        np.subtract(cos_o, cos_i, out=t0)
        c1 *= t0
        phi_d = np.arctan2(y, c1, out=t3)
        # Indices as core.grid computes them; φd folded onto [0, π) by reciprocity.
        neg = np.less(phi_d, zero, out=bbuf[: phi_d.size])
        np.multiply(neg, pi, out=t0)
        phi_d += t0
        theta_h *= k_th
        np.sqrt(theta_h, out=theta_h)
        theta_d *= k_td
        phi_d *= k_pd
        i_th = ii
        np.copyto(i_th, theta_h, casting="unsafe")
        np.minimum(i_th, n_th1, out=i_th)
        i_th *= n_td
        np.copyto(it, theta_d, casting="unsafe")
        np.minimum(it, n_td1, out=it)
        i_th += it
        i_th *= n_pd
        np.copyto(it, phi_d, casting="unsafe")
        np.minimum(it, n_pd1, out=it)
        i_th += it  # the flat index
        np.reciprocal(d2, out=t0)
        t0 *= cos_i
        dst = slice(filled, filled + k)
        if compact or k == m:
            res_bin[dst] = i_th
            res_e[dst] = t0
        else:
            np.take(i_th, idx, out=res_bin[dst])
            np.take(t0, idx, out=res_e[dst])
        np.add(idx, lo, out=res_pix[dst])
        filled += k
    # Views of the full-size outputs (the unlit pixels' slack is at most 12 bytes a pixel).
    return PixelBins(res_pix[:filled], res_bin[:filled].astype(np.int64), res_e[:filled])


class Samples(NamedTuple):
    """BRDF samples of one image (sparse: one row per usable pixel).

    Attributes
    ----------
    bins : ndarray, shape (M,), int64
        Flat bin indices.
    values : ndarray, shape (M, 3), float32
        BRDF values (1/sr), R, G, B; NaN where the pixel was saturated in that channel.
    """

    bins: np.ndarray
    values: np.ndarray


def brdf_samples(
    radiance: np.ndarray,
    geometry: SphereGeometry,
    light_position: np.ndarray,
    grid: Grid,
    calibration: Calibration,
    *,
    keep_bins: np.ndarray | None = None,
) -> Samples:
    """BRDF samples of an HDR image: ``f = L / (E·k)`` at every usable sphere pixel.

    Parameters
    ----------
    radiance : ndarray, shape (H, W, 3)
        HDR image on the geometry's pixel grid, signal per second.
    geometry : SphereGeometry
    light_position : ndarray, shape (3,)
        Where the light was (world mm), from the arm's actual angle.
    grid : Grid
    calibration : Calibration
    keep_bins : ndarray of bool, shape (grid.size,), keyword-only
        A restricted scan keeps only samples in these bins (a plan's
        :meth:`~core.plans.Plan.bin_mask`, flattened).

    Returns
    -------
    Samples
    """
    mapped = map_pixels(geometry, light_position, grid)
    pixel, bins, irr = mapped
    if keep_bins is not None:
        sel = keep_bins[bins]
        pixel, bins, irr = pixel[sel], bins[sel], irr[sel]
    lum = pixel_radiance(radiance, geometry, pixel)
    inv_k = (1.0 / calibration.scale).astype(np.float32)
    inv_e = np.reciprocal(irr)
    scale = np.empty_like(inv_e)
    for c in range(3):  # a strided column at a time: broadcasting over a length-3 axis is slow
        np.multiply(inv_e, inv_k[c], out=scale)
        lum[:, c] *= scale
    return Samples(bins, lum)


def pixel_radiance(radiance: np.ndarray, geometry: SphereGeometry, pixel: np.ndarray) -> np.ndarray:
    """HDR values (M, 3) float32 at the geometry's pixels ``pixel`` (indices, shape (M,))."""
    cam = geometry.bench.camera
    if radiance.shape != (cam.height, cam.width, 3):
        raise ValueError(
            f"HDR image is {radiance.shape[1]}×{radiance.shape[0]}, the geometry's grid "
            f"{cam.width}×{cam.height}"
        )
    # Pixels are in row-major order, so this gather walks the image forwards.
    lum = np.take(radiance.reshape(-1, 3), geometry.flat[pixel], axis=0)
    return lum.astype(np.float32, copy=False)


def reference_calibration(
    radiance: np.ndarray,
    geometry: SphereGeometry,
    light_position: np.ndarray,
    *,
    albedo: float,
) -> Calibration:
    """The radiometric scale from an HDR image of the white reference sphere.

    The reference must sit where the sample sits (same geometry); see
    :func:`core.radiometry.scale_from_reference`.
    """
    mapped = map_pixels(geometry, light_position, Grid(1, 1, 1))
    lum = pixel_radiance(radiance, geometry, mapped.pixel)
    return scale_from_reference(lum, mapped.irradiance, albedo=albedo)


class Accumulator:
    """Running count, sum and sum of squares per bin and channel, for the live preview.

    Parameters
    ----------
    grid : Grid

    Attributes
    ----------
    count : ndarray, shape (3, grid.size), int32
    total, total_sq : ndarray, shape (3, grid.size), float64
    """

    def __init__(self, grid: Grid) -> None:
        self.grid = grid
        self.count = np.zeros((3, grid.size), dtype=np.int32)
        self.total = np.zeros((3, grid.size), dtype=np.float64)
        self.total_sq = np.zeros((3, grid.size), dtype=np.float64)

    def add(self, samples: Samples) -> None:
        """Add one image's samples (NaN values are skipped per channel)."""
        bins = np.asarray(samples.bins, dtype=np.int64)
        values = samples.values
        if bins.size == 0:
            return
        # ufunc.at's fast path (matching dtypes, 1-D int64 indices) scatters straight into
        # the running arrays: no grid-sized temporaries, whatever the image size.
        finite = np.isfinite(values)
        all_finite = bool(finite.all())
        if all_finite:
            counts = np.bincount(bins, minlength=self.grid.size)
            self.count += counts.astype(np.int32)[None]
        for c in range(3):
            v = values[:, c].astype(np.float64)
            if not all_finite:
                ok = finite[:, c]
                np.add.at(self.count[c], bins, ok.astype(np.int32))
                v[~ok] = 0.0
            np.add.at(self.total[c], bins, v)
            v *= v
            np.add.at(self.total_sq[c], bins, v)

    def mean(self) -> np.ndarray:
        """Running mean, shape (3, *grid.shape); NaN where a bin has no sample."""
        with np.errstate(invalid="ignore", divide="ignore"):
            m = self.total / self.count
        return np.where(self.count > 0, m, np.nan).reshape(3, *self.grid.shape)

    def std(self) -> np.ndarray:
        """Running standard deviation (population), shape (3, *grid.shape); NaN if empty."""
        with np.errstate(invalid="ignore", divide="ignore"):
            m = self.total / self.count
            var = np.maximum(self.total_sq / self.count - m * m, 0.0)
        return np.where(self.count > 0, np.sqrt(var), np.nan).reshape(3, *self.grid.shape)


def trimmed_mean(
    bins: np.ndarray, values: np.ndarray, *, n_bins: int, cut: float = TRIM
) -> tuple[np.ndarray, np.ndarray]:
    """Per bin and channel: drop ``floor(cut·n)`` samples at each end, average the rest.

    Parameters
    ----------
    bins : ndarray, shape (M,), int
        Flat bin indices in ``[0, n_bins)``.
    values : ndarray, shape (M, 3) or (M,)
        Samples; NaN ones are left out (per channel) before counting.
    n_bins : int, keyword-only
    cut : float, keyword-only
        Fraction to drop at each end, in [0, 0.5).

    Returns
    -------
    mean : ndarray, shape (3, n_bins) (or (n_bins,) for 1-D values), float64
        NaN where a bin has no sample.
    count : ndarray, same shape, int64
        Samples per bin before trimming.
    """
    if not 0.0 <= cut < 0.5:
        raise ValueError(f"cut must be in [0, 0.5), got {cut}")
    bins = np.asarray(bins, dtype=np.int64)
    vals = np.asarray(values, dtype=np.float64)
    one = vals.ndim == 1
    vals = vals[:, None] if one else vals
    means = np.full((vals.shape[1], n_bins), np.nan)
    counts = np.zeros((vals.shape[1], n_bins), dtype=np.int64)
    for c in range(vals.shape[1]):
        ok = np.isfinite(vals[:, c])
        b, v = bins[ok], vals[ok, c]
        if b.size == 0:
            continue
        order = np.lexsort((v, b))
        b, v = b[order], v[order]
        starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        n = np.diff(np.r_[starts, b.size])
        group = np.repeat(np.arange(starts.size), n)
        rank = np.arange(b.size) - starts[group]
        k = np.floor(cut * n + 1e-9).astype(np.int64)[group]
        kept = (rank >= k) & (rank < n[group] - k)
        sums = np.bincount(group[kept], weights=v[kept], minlength=starts.size)
        used = np.bincount(group[kept], minlength=starts.size)
        means[c, b[starts]] = sums / used
        counts[c, b[starts]] = n
    return (means[0], counts[0]) if one else (means, counts)
