"""Sphere pixels to BRDF samples in (θh, θd, φd) bins, running accumulators, trimmed means.

Mapping
-------
Every pixel whose ray hits the sphere has a fixed surface point ``P = R n`` (sphere centre at
the origin), normal ``n`` and view direction ``wo``; only the light ``L`` moves. Everything
that depends on the pixel alone (n, wo, m = n × wo, cos θo) is stored once per session in
float32; per arm angle the mapping needs only the dot products of ``L`` with n, wo, m and
the components of ``n × L`` (two small matrix products), then, with ``d = |L − P|``:

- ``d² = |L|² + R² − 2R (L·n)``; ``cos θi = (L·n − R)/d``; ``wi·wo = (L·wo − R cos θo)/d``;
- ``θd = arccos(sqrt((1 + wi·wo)/2))`` (half the angle between wi and wo);
- ``θh = atan2(|n × wi + m|, cos θi + cos θo)`` with ``n × wi = (n × L)/d``: accurate near
  the specular peak, where the first MERL θh bin is only 0.01° wide;
- ``φd = atan2(wi·m, cos θd·(cos θo − cos θi))`` with ``wi·m = (L·m)/d``, the azimuth of wi
  about the half vector measured from the plane of n and h, which is what MERL's rotations
  give (Binet–Cauchy turns the triple products into these dot products; both arguments
  carry the same positive factor ``1/(|s| sin θh)``). Reciprocity's fold onto [0, π) is
  ``atan2(|y|, sgn(y)·x)``.

The bins equal :func:`core.coords.half_diff`'s except within float32 rounding (~1e-6 rad)
of a bin edge, and where θh or θd is 0, where φd is undefined and the reference reader's
choice depends on the tangent frame (tests/core/test_binning.py checks exactly this on
random benches and on pixels placed on edges). BRDF value: ``f = L / (E·k)`` with the
near-field irradiance ``E = cos θi/d²`` (unit intensity) and the scale ``k`` from
:mod:`core.acquisition.radiometry`. The numpy path works a cache-sized chunk of pixels at a time,
every temporary in a preallocated buffer (:mod:`core.acquisition._binning_numpy`).

Compiled path: with numba importable and ``BRDFLAB_NUMBA`` not ``0``, :func:`brdf_samples`,
:meth:`Accumulator.add` and :meth:`Accumulator.add_image` run the fused loops of
:mod:`core.acquisition._binning_kernel` (same math on the same float32 geometry, same bins and
values; see there). :func:`map_pixels` (calibration, tests) always takes the numpy path.

Pixels used: light and view both more than ``min_cos`` above the horizon (grazing pixels
mix sphere and background and carry the largest errors), not hidden by the light's housing,
finite radiance (not saturated).

Final value
-----------
The paper's robust estimate: per bin and channel, sort the samples, drop the lowest and
the highest ``floor(0.25·n)`` and average the rest (``scipy.stats.trim_mean(x, 0.25)``).
Sessions keep every sample (bin, RGB) per arm angle, of every bin a photo sees, so this
is exact (to float16 rounding, :func:`core.acquisition.session.pack_samples`), and the
running :class:`Accumulator` (count, sum, sum of squares) serves the live preview.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from core.acquisition._binning_numpy import CHUNK, grid_scales, mapped_chunks
from core.acquisition.bench import Bench, ray_hits, sphere_pixels
from core.acquisition.radiometry import RadiometricScale, scale_from_reference
from core.compiled import kernel
from core.grid import Grid

#: Samples added to the accumulators at a time (their float64 copies stay in cache).
ACC_CHUNK = 32768

#: The paper's trimming: drop this fraction of samples at each end of a bin.
TRIM = 0.25


def _kernel() -> ModuleType | None:
    """:mod:`core.acquisition._binning_kernel`, or None: numba missing, or ``BRDFLAB_NUMBA=0``.

    Imported at the first image (:func:`core.compiled.kernel`). Without it the numpy path
    below gives the same results (see :mod:`core.acquisition._binning_kernel` for how close).
    """
    return kernel("acquisition._binning_kernel")


@dataclass(frozen=True)
class BinningOptions:
    """Which pixels make samples.

    Attributes
    ----------
    min_cos : float
        Minimum cos θi and cos θo (0.2: 78°). Near the outline and the terminator the
        radiance changes within a pixel, and a 2×2-binned pixel takes its colours from
        photosites one raw pixel apart (docs/acceptance.md, "The binning's grazing limit",
        has what 0.05 and 0.2 leave).
    light_radius_mm : float
        Radius of the light's housing: pixels whose line of sight passes within this
        distance of the light are hidden (the light stands in front of the camera at
        small arm angles). 0 disables the test.
    cfa : str or None
        The raw's Bayer pattern (a key of :data:`BAYER`). A binned pixel takes red and blue
        from one photosite each, a quarter of a binned pixel off its centre in opposite
        directions: towards grazing light the irradiance there differs from the centre's by
        ~1 % (cos θi changes fast), and dividing all three colours by the centre's left red
        and blue ±1.4 % off at θd 75–79° (``docs/photo-plans.md``). With the pattern known
        each colour is divided by the mean irradiance over its own photosites. None: by the
        centre's.
    """

    min_cos: float = 0.2
    light_radius_mm: float = 30.0
    cfa: str | None = None

    def __post_init__(self) -> None:
        if self.cfa is not None:
            bayer_block(self.cfa)

    @classmethod
    def of_plan(cls, plan: Any) -> BinningOptions:
        """The binning a plan was made for: a photo plan records its grazing limit
        (``meta["min_cos"]``, ``brdflab analyze --min-cos``); others take the default."""
        meta = getattr(plan, "meta", None) or {}
        value = meta.get("min_cos")
        if isinstance(value, int | float) and 0.0 < value < 1.0:
            return cls(min_cos=float(value))
        return cls()


#: Bayer 2×2 blocks by name: colour (0 R, 1 G, 2 B) of photosites (0, 0), (1, 0), (0, 1), (1, 1)
#: as (col, row) within the block.
BAYER = {"RGGB": (0, 1, 1, 2), "BGGR": (2, 1, 1, 0), "GRBG": (1, 0, 2, 1), "GBRG": (1, 2, 0, 1)}
#: Those photosites, raw pixels from the block's first: binned pixel c's are at 2c + site, which
#: is c + (site − 0.5)/2 in the binned image (:func:`core.acquisition.hdr.binned_camera`).
SITES = np.array([(0, 0), (1, 0), (0, 1), (1, 1)], dtype=float)


def bayer_block(cfa: str) -> np.ndarray:
    """The colours of :data:`SITES` for Bayer pattern ``cfa``, (4,) int; ValueError if unknown."""
    if cfa not in BAYER:
        raise ValueError(f"unknown Bayer pattern {cfa!r}; known: {', '.join(BAYER)}")
    return np.array(BAYER[cfa])


class SphereGeometry:
    """Per-pixel quantities of the sphere that do not depend on the light.

    Parameters
    ----------
    bench : Bench
        Its camera must be the pixel grid of the HDR images (see
        :func:`core.acquisition.hdr.binned_camera`).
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
        self._p = np.ascontiguousarray((hits.points[keep] - centre).T, dtype=np.float32)
        self._set_directions(hits.normals[keep], wo[keep])
        self._eye = cam.centre - centre
        self._sites = self._site_points() if self.options.cfa is not None else None

    def _site_points(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per photosite of the Bayer block: its point on the sphere (relative to the centre)
        and the normal there, (3, N) float32 each (the centre's where the site's ray misses)."""
        cam, sphere = self.bench.camera, self.bench.sphere
        out = []
        for site in SITES:
            hit, points, normals = ray_hits(cam, sphere, self.pixels + (site - 0.5) / 2)
            p, n = self._p.copy(), self._n.copy()
            p[:, hit] = (points - sphere.centre).T
            n[:, hit] = normals.T
            out.append((p, n))
        return out

    def colour_gains(
        self, light_position: np.ndarray, pixels: np.ndarray | None = None
    ) -> np.ndarray | None:
        """Per usable pixel and colour, the centre's irradiance over the mean of its colour's
        photosites' (N, 3) float32: what turns ``L/E_centre`` into ``L/E_colour``. None
        without a Bayer pattern (``options.cfa``). ``pixels`` (indices into the usable
        pixels): only those, (len(pixels), 3)."""
        if self._sites is None:
            return None
        light = (np.asarray(light_position, dtype=np.float64) - self.bench.sphere.centre).astype(
            np.float32
        )[:, None]
        at = slice(None) if pixels is None else pixels

        def irradiance(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
            d = light - points
            r2 = np.einsum("ij,ij->j", d, d)
            cos = np.einsum("ij,ij->j", d, normals)
            return np.maximum(cos, 0.0) / (r2 * np.sqrt(r2))

        centre = irradiance(self._p[:, at], self._n[:, at])
        block = bayer_block(self.options.cfa)
        sums = np.zeros((3, centre.size), dtype=np.float32)
        for k, (points, normals) in enumerate(self._sites):
            sums[block[k]] += irradiance(points[:, at], normals[:, at])
        sums[1] *= 0.5  # two green photosites
        with np.errstate(invalid="ignore", divide="ignore"):
            gains = np.where((sums > 0) & (centre > 0), centre / sums, 1.0)
        return np.ascontiguousarray(gains.T, dtype=np.float32)

    def _set_directions(self, n: np.ndarray, wo: np.ndarray) -> None:
        """The per-pixel arrays the mapping reads, from unit normals and view directions (N, 3).

        Structure of arrays (one row per component), float32: everything here is fixed for
        a session; per light only dot products with L change. (Points are relative to the
        sphere centre, ``_p``: small numbers keep float32 exact to ~1e-6 mm.)
        """
        f32 = np.float32
        cos_o = np.sum(wo * n, axis=1)
        self._n = np.ascontiguousarray(n.T, dtype=f32)
        # wo and m = n × wo stacked, so one (2, 6) @ (6, N) product gives L·wo and L·m.
        self._wm = np.ascontiguousarray(np.concatenate([wo.T, np.cross(n, wo).T]), dtype=f32)
        self._cos_o = cos_o.astype(f32)
        # R·cos θo / 2: the surface point is R·n, so (L − P)·wo = L·wo − R cos θo.
        self._rco_half = (0.5 * self.bench.sphere.radius * cos_o).astype(f32)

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
    n_all = len(geometry)
    res_pix = np.empty(n_all, dtype=np.int64)
    res_bin = np.empty(n_all, dtype=np.int64)
    res_e = np.empty(n_all, dtype=np.float32)
    filled = 0
    for c in mapped_chunks(geometry, light_position, grid, chunk=chunk):
        bins = c.pick(c.bins)
        dst = slice(filled, filled + bins.size)
        res_bin[dst] = bins
        np.divide(c.pick(c.cos_i), c.pick(c.d2), out=res_e[dst])
        res_pix[dst] = c.pixels()
        filled += bins.size
    # Views of the full-size outputs (the unlit pixels' slack is at most 20 bytes a pixel).
    return PixelBins(res_pix[:filled], res_bin[:filled], res_e[:filled])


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
    calibration: RadiometricScale,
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
    calibration : RadiometricScale
    keep_bins : ndarray of bool, shape (grid.size,), keyword-only
        Keep only samples in these bins (e.g. a plan's :meth:`~core.plans.Plan.bin_mask`,
        flattened). A scan keeps every bin (None).

    Returns
    -------
    Samples
    """
    _check_image(radiance, geometry)
    rows = _rows(radiance, geometry, light_position)
    inv_k = (1.0 / calibration.scale).astype(np.float32)
    n_all = len(geometry)
    res_bin = np.empty(n_all, dtype=np.int64)
    res_val = np.empty((n_all, 3), dtype=np.float32)
    kernel = _kernel()
    if kernel is not None:  # one fused compiled pass
        filled = _run_fill(
            kernel, rows, geometry, light_position, grid, inv_k, keep_bins, out=(res_bin, res_val)
        )
        return Samples(res_bin[:filled], res_val[:filled])
    scale = np.empty(min(CHUNK, max(n_all, 1)), dtype=np.float32)
    filled = 0
    # One pass per chunk, mapping to values, while the chunk's arrays are still in cache.
    for c in mapped_chunks(geometry, light_position, grid):
        inv_e = np.divide(c.d2, c.cos_i, out=c.d2)  # 1/E = d²/cos θi
        bins, inv_e = c.pick(c.bins), c.pick(inv_e)
        flat = c.pick_full(geometry.flat[c.start : c.start + c.size])
        if keep_bins is not None:
            ok = keep_bins[bins]
            if not ok.all():
                sel = np.flatnonzero(ok)
                bins, inv_e, flat = bins[sel], inv_e[sel], flat[sel]
        k = bins.size
        dst = slice(filled, filled + k)
        res_bin[dst] = bins
        lum = res_val[dst]
        # Pixels are in row-major order, so this gather walks the image forwards.
        np.take(rows, flat, axis=0, out=lum)
        s = scale[:k]
        for ch in range(3):  # a strided column at a time: broadcasting over 3 is slow
            np.multiply(inv_e, inv_k[ch], out=s)
            np.multiply(lum[:, ch], s, out=lum[:, ch])
        filled += k
    return Samples(res_bin[:filled], res_val[:filled])


def _run_fill(
    kernel: ModuleType,
    rows: np.ndarray,
    geometry: SphereGeometry,
    light_position: np.ndarray,
    grid: Grid,
    inv_k: np.ndarray,
    keep_bins: np.ndarray | None,
    *,
    acc: Accumulator | None = None,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> int:
    """The compiled path: samples into ``out`` (bins (N,), values (N, 3)), or into ``acc``.

    A chunk at a time: the kernel's ``prepare``, numpy's float32 arccos/arctan2 (SIMD, and
    the numpy path's own), the kernel's ``finish``. Returns the number of samples.
    """
    sphere = geometry.bench.sphere
    L = np.asarray(light_position, dtype=np.float64) - sphere.centre
    hidden = geometry.hidden_by_light(light_position)
    radius = float(sphere.radius)
    f32 = np.float32
    consts = np.array(
        [L @ L + radius * radius, -2.0 * radius, radius, geometry.options.min_cos], dtype=f32
    )
    scales = np.array(grid_scales(grid), dtype=f32)
    dims = np.array(grid.shape, dtype=np.int64)
    clamp = not geometry.options.min_cos > 0.0
    lf = L.astype(f32)
    if keep_bins is None:
        keep = np.zeros(0, dtype=bool)
    else:  # the numpy path indexes it with the bins: the same bins, one flat array
        keep = np.ascontiguousarray(np.asarray(keep_bins).reshape(grid.size), dtype=bool)
    rows = np.ascontiguousarray(rows)
    n_all = len(geometry)
    width = min(CHUNK, max(n_all, 1))
    use = np.empty(width, dtype=bool)
    cd, hs, hc, gy, gx, inv_e = np.empty((6, width), dtype=f32)
    if acc is None:
        assert out is not None
        out_bins, out_vals = out
        sums: tuple[np.ndarray, ...] = (np.zeros(0), *(np.zeros((3, 0)),) * 3)
    else:
        out_bins, out_vals = np.zeros(0, dtype=np.int64), np.zeros((0, 3), dtype=f32)
        sums = acc._arrays()
    filled = 0
    for lo in range(0, n_all, CHUNK):
        hi = min(n_all, lo + CHUNK)
        k = hi - lo
        g = geometry
        lit = kernel.prepare(
            *g._n[:, lo:hi], *g._wm[:, lo:hi], g._cos_o[lo:hi], g._rco_half[lo:hi],
            lf, consts, use[:k], cd, hs, hc, gy, gx, inv_e,
        )  # fmt: skip
        if hidden is not None:
            use[:k] &= ~hidden[lo:hi]
            lit = np.count_nonzero(use[:k])
        if lit == 0:
            continue
        with np.errstate(invalid="ignore"):  # NaN only at unlit pixels, skipped
            theta_d = np.arccos(cd[:k], out=cd[:k])
            theta_h = np.arctan2(hs[:k], hc[:k], out=hs[:k])
            phi_d = np.arctan2(gy[:k], gx[:k], out=gy[:k])
        j0 = 0
        while True:
            r = kernel.finish(
                lo, j0, k, use, theta_d, theta_h, phi_d, inv_e, geometry.flat, rows, keep, scales,
                inv_k, dims, clamp, acc is not None, out_bins, out_vals, filled, *sums,
            )  # fmt: skip
            if r >= 0:
                filled = r
                break
            # A non-finite value and no NaN counts yet: allocate them, go on from there.
            assert acc is not None
            j0 = -1 - r
            acc._nan = np.zeros((3, grid.size), dtype=np.float64)
            sums = acc._arrays()
    return filled


def _rows(radiance: np.ndarray, geometry: SphereGeometry, light_position: np.ndarray) -> np.ndarray:
    """The image as (H·W, 3) float32 rows, each colour of a usable pixel scaled by
    :meth:`SphereGeometry.colour_gains` (a copy then; the caller's image is left alone)."""
    rows = radiance.reshape(-1, 3)
    gains = geometry.colour_gains(light_position)
    if gains is None:
        return rows if rows.dtype == np.float32 else rows.astype(np.float32)
    rows = rows.astype(np.float32, copy=True)
    rows[geometry.flat] *= gains
    return rows


def _check_image(radiance: np.ndarray, geometry: SphereGeometry) -> None:
    cam = geometry.bench.camera
    if radiance.shape != (cam.height, cam.width, 3):
        raise ValueError(
            f"HDR image is {radiance.shape[1]}×{radiance.shape[0]}, the geometry's grid "
            f"{cam.width}×{cam.height}"
        )


def pixel_radiance(radiance: np.ndarray, geometry: SphereGeometry, pixel: np.ndarray) -> np.ndarray:
    """HDR values (M, 3) float32 at the geometry's pixels ``pixel`` (indices, shape (M,))."""
    _check_image(radiance, geometry)
    # Pixels are in row-major order, so this gather walks the image forwards.
    lum = np.take(radiance.reshape(-1, 3), geometry.flat[pixel], axis=0)
    return lum.astype(np.float32, copy=False)


def reference_calibration(
    radiance: np.ndarray,
    geometry: SphereGeometry,
    light_position: np.ndarray,
    *,
    albedo: float,
) -> RadiometricScale:
    """The radiometric scale from an HDR image of the white reference sphere.

    The reference must sit where the sample sits (same geometry); see
    :func:`core.acquisition.radiometry.scale_from_reference`.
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
        A new array at each read (one count serves the channels until a NaN sample).
    total, total_sq : ndarray, shape (3, grid.size), float64
    """

    def __init__(self, grid: Grid) -> None:
        self.grid = grid
        # Samples per bin, and per channel the NaN ones among them (allocated at the first).
        # (float64: the pair sums below add 1 or 2 at a time; exact to 2**53)
        self._n = np.zeros(grid.size, dtype=np.float64)
        self._nan: np.ndarray | None = None
        self.total = np.zeros((3, grid.size), dtype=np.float64)
        self.total_sq = np.zeros((3, grid.size), dtype=np.float64)

    @property
    def count(self) -> np.ndarray:
        """Finite samples per bin and channel, shape (3, grid.size), int32 (a copy)."""
        n = np.broadcast_to(self._n, (3, self.grid.size))
        return (n if self._nan is None else n - self._nan).astype(np.int32)

    def measured_bins(self, mask: np.ndarray | None = None) -> int:
        """Bins with a finite sample in some channel (among ``mask``'s, bool (grid.size,))."""
        n = self._n if self._nan is None else self._n - self._nan.min(axis=0)
        if mask is not None:
            n = n[np.asarray(mask, dtype=bool).reshape(self.grid.size)]
        return int(np.count_nonzero(n > 0))

    def add(self, samples: Samples) -> None:
        """Add one image's samples (NaN values are skipped per channel)."""
        bins = np.asarray(samples.bins, dtype=np.int64)
        values = np.asarray(samples.values)
        kernel = _kernel()
        if kernel is not None and values.dtype == np.float32 and values.shape == (bins.size, 3):
            bins, values = np.ascontiguousarray(bins), np.ascontiguousarray(values)
            bad = -1 if self._nan is not None else kernel.first_nonfinite(values, 0)
            if bad >= 0:  # the NaN counts exist from the first non-finite value on
                kernel.scatter(bins, values, *self._arrays(), 0, bad)
                self._nan = np.zeros((3, self.grid.size), dtype=np.float64)
            kernel.scatter(bins, values, *self._arrays(), max(bad, 0), bins.size)
            return
        m = min(ACC_CHUNK, bins.size) // 2
        buf = np.empty((4, m), dtype=np.float64)
        for lo in range(0, bins.size, ACC_CHUNK):
            self._add_chunk(bins[lo : lo + ACC_CHUNK], values[lo : lo + ACC_CHUNK], buf)

    def add_image(
        self,
        radiance: np.ndarray,
        geometry: SphereGeometry,
        light_position: np.ndarray,
        calibration: RadiometricScale,
        *,
        keep_bins: np.ndarray | None = None,
    ) -> None:
        """``add(brdf_samples(radiance, geometry, light_position, self.grid, ...))`` in one pass.

        With the compiled kernel the samples go straight into the accumulators (no sample
        arrays); for when they are not stored (the live preview of a rerun, a benchmark).
        """
        kernel = _kernel()
        if kernel is None:
            self.add(
                brdf_samples(
                    radiance, geometry, light_position, self.grid, calibration, keep_bins=keep_bins
                )
            )
            return
        _check_image(radiance, geometry)
        rows = _rows(radiance, geometry, light_position)
        inv_k = (1.0 / calibration.scale).astype(np.float32)
        _run_fill(kernel, rows, geometry, light_position, self.grid, inv_k, keep_bins, acc=self)

    def _arrays(self) -> tuple[np.ndarray, ...]:
        """count, nan (or an empty (3, 0)), total, total_sq for the kernel."""
        nan = np.zeros((3, 0)) if self._nan is None else self._nan
        return self._n, nan, self.total, self.total_sq

    def _add_chunk(self, b: np.ndarray, v: np.ndarray, buf: np.ndarray) -> None:
        bad = ~np.isfinite(v)
        if bad.any():
            v = np.where(bad, np.float32(0.0), v)  # adds nothing; counted off below
            if self._nan is None:
                self._nan = np.zeros((3, self.grid.size), dtype=np.float64)
            rows = np.flatnonzero(bad.any(axis=1))
            for c in range(3):
                np.add.at(self._nan[c], b[rows], bad[rows, c].astype(np.float64))
        if b.size % 2:  # the odd one out on its own
            self._scatter(b[-1:], v[-1:].astype(np.float64).T, np.ones(1))
            b, v = b[:-1], v[:-1]
        # Neighbouring pixels often share a bin (~6 in a row at 1600 px across): summing
        # pairs first halves most of the scatters, ufunc.at's cost per element being what
        # bounds this.
        h = b.size // 2
        if h == 0:
            return
        even, odd = b[0::2], b[1::2]
        same = np.equal(even, odd)
        w = buf[0, :h]
        np.copyto(w, same)
        split = np.flatnonzero(~same)
        alone = odd[split]
        e, o, t = buf[1, :h], buf[2, :h], buf[3, :h]
        np.add(w, 1.0, out=t)
        np.add.at(self._n, even, t)
        np.add.at(self._n, alone, np.ones(alone.size))
        for c in range(3):
            np.copyto(e, v[0::2, c])
            np.copyto(o, v[1::2, c])
            for square, acc in ((False, self.total[c]), (True, self.total_sq[c])):
                if square:
                    e *= e
                    o *= o
                np.add.at(acc, alone, o[split])
                np.multiply(o, w, out=t)
                t += e
                np.add.at(acc, even, t)

    def _scatter(self, b: np.ndarray, v: np.ndarray, n: np.ndarray) -> None:
        """Unmerged: ``v`` (3, k) float64 finite values at bins ``b``, ``n`` (k,) counts."""
        np.add.at(self._n, b, n)
        for c in range(3):
            np.add.at(self.total[c], b, v[c])
            np.add.at(self.total_sq[c], b, v[c] * v[c])

    def mean(self) -> np.ndarray:
        """Running mean, shape (3, *grid.shape); NaN where a bin has no sample."""
        count = self.count
        with np.errstate(invalid="ignore", divide="ignore"):
            m = self.total / count
        return np.where(count > 0, m, np.nan).reshape(3, *self.grid.shape)

    def std(self) -> np.ndarray:
        """Running standard deviation (population), shape (3, *grid.shape); NaN if empty."""
        count = self.count
        with np.errstate(invalid="ignore", divide="ignore"):
            m = self.total / count
            var = np.maximum(self.total_sq / count - m * m, 0.0)
        return np.where(count > 0, np.sqrt(var), np.nan).reshape(3, *self.grid.shape)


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
