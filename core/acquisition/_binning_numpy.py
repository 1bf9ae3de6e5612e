"""The numpy path's mapping loop: bins, cos θi and d² of every pixel, a chunk at a time.

The math is :mod:`core.acquisition.binning`'s (its "Mapping" notes); this module does it a
cache-sized chunk of pixels at a time, every temporary in a preallocated float32 buffer: two
small matrix products (the dot products of ``L`` with n, n × ·, wo and m) and ~45 elementwise
passes per chunk. :func:`mapped_chunks` is what :func:`core.acquisition.binning.map_pixels` and
the numpy path of :func:`core.acquisition.binning.brdf_samples` iterate; the compiled path
(:mod:`core.acquisition._binning_kernel`) does the same operations in fused loops.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from core.grid import HALF_PI, Grid

if TYPE_CHECKING:
    from core.acquisition.binning import SphereGeometry

#: Pixels processed at a time: keeps the float32 temporaries in the CPU's cache.
CHUNK = 32768

_F32 = np.float32
_ONE, _HALF = _F32(1.0), _F32(0.5)
_SIGN_BIT = np.int32(-(2**31))


class Chunk(NamedTuple):
    """One chunk of mapped pixels (views into scratch buffers, valid until the next chunk).

    ``bins``, ``cos_i`` (float32) and ``d2`` (float32, squared distance to the light, mm²)
    hold either every pixel of the chunk (``picked`` False; garbage where unlit) or only
    the lit ones (``picked`` True).
    """

    start: int  # first geometry pixel of the chunk
    size: int  # pixels in the chunk
    lit: np.ndarray | None  # lit pixels, indices within the chunk; None: all of them
    picked: bool
    bins: np.ndarray
    cos_i: np.ndarray
    d2: np.ndarray

    def pick(self, a: np.ndarray) -> np.ndarray:
        """``a`` (one of the chunk's arrays) at the lit pixels only."""
        return a if self.picked or self.lit is None else a[self.lit]

    def pick_full(self, a: np.ndarray) -> np.ndarray:
        """``a`` (one value per pixel of the chunk) at the lit pixels only."""
        return a if self.lit is None else a[self.lit]

    def pixels(self) -> np.ndarray:
        """Indices into the geometry of the lit pixels, int64."""
        if self.lit is None:
            return np.arange(self.start, self.start + self.bins.size, dtype=np.int64)
        return self.lit + self.start


def safe_scale(scale: float, top: float, n: int, *, root: bool = False) -> np.float32:
    """``scale`` in float32, lowered by a few ulps until the largest angle maps below ``n``.

    ``floor(top·scale)`` (``floor(sqrt(top·scale))`` with ``root``) in float32 must stay
    below ``n`` for ``top`` itself in float32 (arccos and arctan2 may round π/2 and π up):
    then no index needs clamping. The change, ~1e-7 relative, only moves values within
    float32 rounding of a bin edge.
    """
    k, t = np.float32(scale), np.float32(top)
    while True:
        v = t * k
        if (np.sqrt(v) if root else v) < n:
            return k
        k = np.nextafter(k, np.float32(0.0))


def grid_scales(grid: Grid) -> tuple[np.float32, np.float32, np.float32]:
    """The float32 factors from θh (before its square root), θd and φd to bin indices."""
    return (
        safe_scale(grid.n_th * grid.n_th / HALF_PI, HALF_PI, grid.n_th, root=True),
        safe_scale(grid.n_td / HALF_PI, HALF_PI, grid.n_td),
        safe_scale(grid.n_pd / np.pi, np.pi, grid.n_pd),
    )


@dataclass(frozen=True)
class _Light:
    """What the mapping of one light position needs, in float32 (and the grid's integers)."""

    a4: np.ndarray  # rows: L·n and the three components of n × L (linear in n)
    a2: np.ndarray  # rows: (L·wo)/2 and L·m
    c0: np.float32  # |L|² + R²
    m2r: np.float32  # −2R
    rad: np.float32  # R
    min_cos: np.float32
    clamp: bool  # clamp the indices (min_cos ≤ 0)
    k_th: np.float32
    k_td: np.float32
    k_pd: np.float32
    itype: type  # int32 arithmetic is faster; int64 for huge grids
    n_max: tuple[np.integer, np.integer, np.integer]  # n_th − 1, n_td − 1, n_pd − 1
    n_td: np.integer
    n_pd: np.integer
    hidden: np.ndarray | None  # pixels behind the light's housing

    @classmethod
    def of(cls, geometry: SphereGeometry, light_position: np.ndarray, grid: Grid) -> _Light:
        sphere = geometry.bench.sphere
        L = np.asarray(light_position, dtype=np.float64) - sphere.centre
        radius = float(sphere.radius)
        lx, ly, lz = L
        a4 = np.array([[lx, ly, lz], [0.0, lz, -ly], [-lz, 0.0, lx], [ly, -lx, 0.0]], dtype=_F32)
        a2 = np.zeros((2, 6), dtype=_F32)
        a2[0, :3] = 0.5 * L
        a2[1, 3:] = L
        # Scales a hair below the exact ones (see safe_scale) keep θd ≤ π/2 and φd ≤ π inside
        # their ranges without a clamp, and θh ≤ π/2 too: min_cos > 0 keeps both directions
        # above the horizon. Otherwise every index is clamped, as core.grid does.
        k_th, k_td, k_pd = grid_scales(grid)
        itype = np.int32 if grid.size < 2**31 else np.int64
        return cls(
            a4=a4,
            a2=a2,
            # d² = |L − R n|² = |L|² + R² − 2R (L·n).
            c0=_F32(L @ L + radius * radius),
            m2r=_F32(-2.0 * radius),
            rad=_F32(radius),
            min_cos=_F32(geometry.options.min_cos),
            clamp=not geometry.options.min_cos > 0.0,
            k_th=k_th,
            k_td=k_td,
            k_pd=k_pd,
            itype=itype,
            n_max=(itype(grid.n_th - 1), itype(grid.n_td - 1), itype(grid.n_pd - 1)),
            n_td=itype(grid.n_td),
            n_pd=itype(grid.n_pd),
            hidden=geometry.hidden_by_light(light_position),
        )


class _Buffers:
    """The scratch arrays of one mapping, a chunk wide."""

    def __init__(self, width: int, itype: type) -> None:
        self.q4 = np.empty((4, width), dtype=_F32)
        self.q2 = np.empty((2, width), dtype=_F32)
        self.f = np.empty((6, width), dtype=_F32)
        self.i = np.empty((3, width), dtype=itype)
        self.b = np.empty(width, dtype=bool)
        self.s = np.empty(width, dtype=np.int32)


class _Work:
    """One chunk's arrays: views of the geometry and of the buffers, or their lit parts."""

    def __init__(
        self, geometry: SphereGeometry, light: _Light, bufs: _Buffers, sl: slice, m: int
    ) -> None:
        self.geometry, self.light, self.bufs, self.sl, self.m = geometry, light, bufs, sl, m
        self.a, self.kx, self.ky, self.kz = q4 = bufs.q4[:, :m]
        np.matmul(light.a4, geometry._n[:, sl], out=q4)
        self.d2, self.inv_d, self.cos_i, self.t0, self.t1, self.t2 = (b[:m] for b in bufs.f)

    def lit(self) -> np.ndarray:
        """d², 1/d and cos θi; the indices of the pixels lit above ``min_cos`` and not hidden."""
        light = self.light
        np.multiply(self.a, light.m2r, out=self.d2)
        self.d2 += light.c0
        np.sqrt(self.d2, out=self.inv_d)
        np.reciprocal(self.inv_d, out=self.inv_d)
        np.subtract(self.a, light.rad, out=self.cos_i)
        self.cos_i *= self.inv_d
        use = np.greater(self.cos_i, light.min_cos, out=self.bufs.b[: self.m])
        if light.hidden is not None:
            use &= ~light.hidden[self.sl]
        return np.flatnonzero(use)

    def view_terms(self) -> None:
        """(L·wo)/2 and L·m, and the geometry's m, cos θo and R cos θo/2 of the chunk."""
        geometry, bufs, sl, m = self.geometry, self.bufs, self.sl, self.m
        q2 = bufs.q2[:, :m]
        np.matmul(self.light.a2, geometry._wm[:, sl], out=q2)
        self.bh, self.g = q2
        self.mx, self.my, self.mz = geometry._wm[3:, sl]
        self.cos_o, self.rco_half = geometry._cos_o[sl], geometry._rco_half[sl]
        self.ii, self.it, self.ip = bufs.i[:, :m]

    def compact(self, lit: np.ndarray) -> None:
        """Keep the lit pixels only (cheaper when most are unlit)."""
        k = lit.size
        for name in ("kx", "ky", "kz", "bh", "g", "mx", "my", "mz", "cos_o", "rco_half"):
            setattr(self, name, getattr(self, name)[lit])
        self.inv_d, self.cos_i, self.d2 = self.inv_d[lit], self.cos_i[lit], self.d2[lit]
        for name in ("t0", "t1", "t2", "ii", "it", "ip"):
            setattr(self, name, getattr(self, name)[:k])

    def theta_d(self) -> None:
        """cos θd into ``t0`` (kept for φd), the θd index into ``it``."""
        # cos²θd = (1 + wi·wo)/2, wi·wo = (L·wo − R cos θo)/d.
        cd = self.t0
        np.subtract(self.bh, self.rco_half, out=cd)
        cd *= self.inv_d
        cd += _HALF
        with np.errstate(invalid="ignore"):  # < 0 only by rounding, at unlit pixels
            np.sqrt(cd, out=cd)
        np.fmin(cd, _ONE, out=cd)  # cos θd (NaN → 1)
        theta_d = np.arccos(cd, out=self.t1)
        theta_d *= self.light.k_td
        np.copyto(self.it, theta_d, casting="unsafe")

    def theta_h(self) -> None:
        """The θh index into ``ii``."""
        # |n × (wi + wo)| = |(n × L)/d + n × wo|: no cancellation near the peak.
        kx, ky, kz, inv_d = self.kx, self.ky, self.kz, self.inv_d
        kx *= inv_d
        kx += self.mx
        ky *= inv_d
        ky += self.my
        kz *= inv_d
        kz += self.mz
        kx *= kx
        ky *= ky
        kx += ky
        kz *= kz
        kx += kz
        np.sqrt(kx, out=kx)
        np.add(self.cos_i, self.cos_o, out=self.t1)
        theta_h = np.arctan2(kx, self.t1, out=self.t1)
        theta_h *= self.light.k_th
        np.sqrt(theta_h, out=theta_h)
        np.copyto(self.ii, theta_h, casting="unsafe")

    def phi_d(self) -> None:
        """The φd index into ``ip`` (after :meth:`theta_d`, whose cos θd it reads)."""
        # φd = atan2(wi·m, cos θd (cos θo − cos θi)), wi·m = (L·m)/d (P·m = R n·m = 0).
        # Reciprocity folds φd + π onto φd: atan2(|y|, sgn(y)·x) is φd mod π, in [0, π].
        g, t2 = self.g, self.t2
        g *= self.inv_d
        np.subtract(self.cos_o, self.cos_i, out=t2)
        sign = np.bitwise_and(g.view(np.int32), _SIGN_BIT, out=self.bufs.s[: g.size])
        np.bitwise_xor(t2.view(np.int32), sign, out=t2.view(np.int32))
        t2 *= self.t0
        np.abs(g, out=g)
        phi_d = np.arctan2(g, t2, out=t2)
        phi_d *= self.light.k_pd
        np.copyto(self.ip, phi_d, casting="unsafe")

    def flat_index(self) -> np.ndarray:
        """The flat bin index as core.grid computes it, in ``ii``."""
        light, ii, it, ip = self.light, self.ii, self.it, self.ip
        if light.clamp:  # each axis into its range, as core.grid does
            np.minimum(ii, light.n_max[0], out=ii)
            np.minimum(it, light.n_max[1], out=it)
            np.minimum(ip, light.n_max[2], out=ip)
        ii *= light.n_td
        ii += it
        ii *= light.n_pd
        ii += ip
        return ii


def mapped_chunks(
    geometry: SphereGeometry, light_position: np.ndarray, grid: Grid, *, chunk: int = CHUNK
) -> Iterator[Chunk]:
    """Bins, cos θi and d² of every pixel, a cache-sized chunk at a time (chunks with no lit
    pixel are skipped)."""
    light = _Light.of(geometry, light_position, grid)
    n_all = len(geometry)
    bufs = _Buffers(min(chunk, max(n_all, 1)), light.itype)
    for lo in range(0, n_all, chunk):
        sl = slice(lo, lo + chunk)
        m = min(chunk, n_all - lo)
        work = _Work(geometry, light, bufs, sl, m)
        lit = work.lit()
        k = lit.size
        if k == 0:
            continue
        work.view_terms()
        picked = 2 * k < m  # mostly unlit: compacting first is cheaper
        if picked:
            work.compact(lit)
        work.theta_d()
        work.theta_h()
        work.phi_d()
        bins = work.flat_index()
        yield Chunk(lo, m, None if k == m else lit, picked, bins, work.cos_i, work.d2)
