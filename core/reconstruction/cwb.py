"""Common Wavelet Basis analysis (Matusik et al. 2003, section 5).

Each corpus BRDF, per channel, is embedded in a zero-padded cube (256³ for MERL's
90×90×180), transformed, and the largest coefficients that reconstruct it to a
relative precision (3 % in the paper) are kept. The union over the corpus is the
Common Wavelet Basis (CWB): a sorted array of flat coefficient indices.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np
import pywt

from core.coords import cosines
from core.errors import ConfigError
from core.grid import Grid
from core.reconstruction.wavelets import coefficient_level, haar3, ihaar3
from core.tabulate import fill_up_theta_d

DOMAINS = ("linear", "cosine", "log")


def cube_side(grid: Grid) -> int:
    """Smallest power of two that holds every axis of ``grid`` (256 for MERL)."""
    return 1 << int(np.ceil(np.log2(max(grid.shape))))


def _cos_weight(grid: Grid) -> np.ndarray:
    ci, co = cosines(*grid.mesh())
    return (np.clip(ci, 0, None) * np.clip(co, 0, None)).astype(np.float32)


def to_domain(values: np.ndarray, grid: Grid, domain: str) -> np.ndarray:
    """Map BRDF values (3, n_th, n_td, n_pd) into the analysis domain; NaN → 0.

    ``linear``: f. ``cosine``: f·cosθi·cosθo (what a renderer integrates).
    ``log``: ln(1 + f·cosθi·cosθo) (after Nielsen et al. 2015; tames the peak).
    """
    v = np.nan_to_num(np.asarray(values, dtype=np.float32), nan=0.0)
    v = np.where(grid.valid, np.maximum(v, 0.0), 0.0)
    if domain == "linear":
        return v
    w = _cos_weight(grid)
    if domain == "cosine":
        return v * w
    if domain == "log":
        return np.log1p(v * w)
    raise ValueError(f"unknown domain {domain!r}; choose from {', '.join(DOMAINS)}")


def from_domain(mapped: np.ndarray, grid: Grid, domain: str) -> np.ndarray:
    """Inverse of :func:`to_domain` on valid bins, NaN at invalid ones.

    A valid bin whose tabulation position has cos θi·cos θo ≈ 0 (on the MERL grid, 45 bins at
    θd's last lower edges) holds no information in the cosine and log domains; it takes the
    value of the nearest such-free bin below it in θd (same θh, φd).
    """
    m = np.asarray(mapped, dtype=np.float64)
    if domain == "linear":
        return np.where(grid.valid, m, np.nan)
    w = _cos_weight(grid).astype(np.float64)
    num = np.expm1(m) if domain == "log" else m
    known = w > 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(known, num / w, np.nan)
    if (grid.valid & ~known).any():
        out = fill_up_theta_d(out, known)
    return np.where(grid.valid, out, np.nan)


class Transform:
    """Forward/inverse 3-D wavelet transform of a cube, in one flat coefficient layout.

    ``haar`` uses :mod:`core.reconstruction.wavelets`; any other PyWavelets name goes through
    ``pywt.wavedecn`` (periodised, so the coefficient count equals the cube size).
    """

    def __init__(self, n: int, wavelet: str = "haar") -> None:
        self.n = n
        self.wavelet = wavelet
        if wavelet != "haar":
            if wavelet not in pywt.wavelist(kind="discrete"):
                raise ValueError(f"unknown wavelet {wavelet!r} (PyWavelets discrete wavelets)")
            proto = pywt.wavedecn(np.zeros((n,) * 3, np.float32), wavelet, mode="periodization")
            _, self._slices = pywt.coeffs_to_array(proto)

    def forward(self, cube: np.ndarray) -> np.ndarray:
        if self.wavelet == "haar":
            return haar3(cube)
        coeffs = pywt.wavedecn(cube, self.wavelet, mode="periodization")
        return pywt.coeffs_to_array(coeffs)[0].astype(np.float32)

    def inverse(self, coeffs: np.ndarray) -> np.ndarray:
        if self.wavelet == "haar":
            return ihaar3(coeffs)
        tree = pywt.array_to_coeffs(coeffs, self._slices, output_format="wavedecn")
        return pywt.waverecn(tree, self.wavelet, mode="periodization").astype(np.float32)


def embed(channel: np.ndarray, n: int) -> np.ndarray:
    """Zero-pad one channel (n_th, n_td, n_pd) into the corner of an (n, n, n) cube."""
    cube = np.zeros((n, n, n), dtype=np.float32)
    cube[: channel.shape[0], : channel.shape[1], : channel.shape[2]] = channel
    return cube


def keep_largest(coeffs: np.ndarray, *, precision: float) -> np.ndarray:
    """Flat indices of the fewest largest coefficients reconstructing to ``precision``.

    For an orthonormal transform the relative error of dropping a set is
    sqrt(Σ dropped c² / Σ c²), so drop the smallest while that stays ≤ ``precision``.
    Only the non-zero coefficients are sorted (a padded BRDF has few), which is what
    keeps the analysis of a whole corpus to minutes.

    Parameters
    ----------
    coeffs : ndarray, any shape
    precision : float, keyword-only
        Relative L2 precision, e.g. 0.03.

    Returns
    -------
    ndarray of int64, sorted flat indices.
    """
    return keep_largest_many(coeffs, precisions=(precision,))[0]


def keep_largest_many(coeffs: np.ndarray, *, precisions: tuple[float, ...]) -> list[np.ndarray]:
    """:func:`keep_largest` for several precisions from one sort (sorted indices each)."""
    flat = coeffs.ravel()
    nz = np.flatnonzero(flat)
    if nz.size == 0:
        return [nz.astype(np.int64) for _ in precisions]
    energy = flat[nz].astype(np.float64) ** 2
    order = np.argsort(energy, kind="stable")
    dropped = np.cumsum(energy[order])
    out = []
    for p in precisions:
        n_drop = int(np.searchsorted(dropped, p**2 * dropped[-1], side="right"))
        out.append(np.sort(nz[order[n_drop:]]).astype(np.int64))
    return out


@dataclass
class CwbAnalysis:
    """Result of :func:`analyze`.

    Attributes
    ----------
    indices : ndarray of int64
        Sorted flat coefficient indices of the CWB in the (n, n, n) cube.
    n : int
        Cube side.
    counts : ndarray, shape (n_brdf, 3)
        Coefficients kept per BRDF and channel.
    names : list of str
    precision, domain, wavelet : the options used.
    """

    indices: np.ndarray
    n: int
    grid: Grid
    counts: np.ndarray
    names: list[str]
    precision: float
    domain: str
    wavelet: str
    meta: dict = field(default_factory=dict)

    def level_sizes(self) -> dict[int, int]:
        """CWB coefficients per level (−1 the scaling coefficient, 0 the coarsest details)."""
        levels, counts = np.unique(coefficient_level(self.indices, self.n), return_counts=True)
        return {int(k): int(v) for k, v in zip(levels, counts, strict=True)}

    def mask(self) -> np.ndarray:
        """Bool cube (n, n, n): True at CWB coefficients."""
        m = np.zeros(self.n**3, dtype=bool)
        m[self.indices] = True
        return m.reshape((self.n,) * 3)


def analyze(
    brdfs: Iterable[tuple[str, np.ndarray]],
    grid: Grid,
    *,
    precision: float = 0.03,
    domain: str = "linear",
    wavelet: str = "haar",
    progress: Callable[[int, str], None] | None = None,
) -> CwbAnalysis:
    """Find the Common Wavelet Basis of a set of BRDFs.

    Parameters
    ----------
    brdfs : iterable of (name, values)
        ``values`` of shape (3, n_th, n_td, n_pd) in 1/sr on ``grid`` (NaN allowed).
    grid : Grid
    precision : float, keyword-only
        Per-BRDF, per-channel relative L2 precision (paper: 0.03).
    domain : {"linear", "cosine", "log"}, keyword-only
    wavelet : str, keyword-only
        ``"haar"`` (the paper) or a PyWavelets name (e.g. ``"db2"``, ``"sym4"``).
    progress : callable(done, name), keyword-only
        Called after each BRDF.

    Returns
    -------
    CwbAnalysis
    """
    return analyze_many(
        brdfs, grid, precisions=(precision,), domain=domain, wavelet=wavelet, progress=progress
    )[0]


def analyze_many(
    brdfs: Iterable[tuple[str, np.ndarray]],
    grid: Grid,
    *,
    precisions: tuple[float, ...],
    domain: str = "linear",
    wavelet: str = "haar",
    progress: Callable[[int, str], None] | None = None,
) -> list[CwbAnalysis]:
    """:func:`analyze` at several precisions from one pass (one transform per BRDF)."""
    if bad := [p for p in precisions if not 0.0 < p < 1.0]:
        raise ConfigError(f"a CWB precision is a relative error in (0, 1), not {bad[0]:g}")
    n = cube_side(grid)
    transform = Transform(n, wavelet)
    unions = [np.zeros(n**3, dtype=bool) for _ in precisions]
    counts: list[list[list[int]]] = [[] for _ in precisions]
    names = []
    for done, (name, values) in enumerate(brdfs, start=1):
        mapped = to_domain(values, grid, domain)
        rows: list[list[int]] = [[] for _ in precisions]
        for channel in mapped:
            coeffs = transform.forward(embed(channel, n))
            for k, kept in enumerate(keep_largest_many(coeffs, precisions=precisions)):
                unions[k][kept] = True
                rows[k].append(kept.size)
        for k in range(len(precisions)):
            counts[k].append(rows[k])
        names.append(name)
        if progress is not None:
            progress(done, name)
    return [
        CwbAnalysis(
            indices=np.flatnonzero(unions[k]).astype(np.int64),
            n=n,
            grid=grid,
            counts=np.asarray(counts[k], dtype=np.int64).reshape(-1, 3),
            names=list(names),
            precision=p,
            domain=domain,
            wavelet=wavelet,
        )
        for k, p in enumerate(precisions)
    ]


def project(values: np.ndarray, cwb: CwbAnalysis) -> np.ndarray:
    """Represent a BRDF with the CWB only: transform, zero the rest, invert.

    Parameters
    ----------
    values : ndarray, shape (3, n_th, n_td, n_pd)

    Returns
    -------
    ndarray, shape (3, n_th, n_td, n_pd), 1/sr, NaN at invalid bins.
    """
    grid = cwb.grid
    transform = Transform(cwb.n, cwb.wavelet)
    mask = cwb.mask()
    mapped = to_domain(values, grid, cwb.domain)
    out = np.empty(mapped.shape, dtype=np.float64)
    for c, channel in enumerate(mapped):
        coeffs = transform.forward(embed(channel, cwb.n))
        coeffs[~mask] = 0.0
        out[c] = transform.inverse(coeffs)[: grid.n_th, : grid.n_td, : grid.n_pd]
    return from_domain(out, grid, cwb.domain)


def _residuals(
    brdfs: Iterable[tuple[str, np.ndarray]], analyses: list[CwbAnalysis]
) -> Iterator[tuple[int, np.ndarray, float]]:
    """For every table (material, channel) and analysis k: (k, r = f − project(f), ‖f‖²).

    One forward transform per table serves every analysis; all-zero tables are skipped.
    """
    first = analyses[0]
    grid, n = first.grid, first.n
    if any(
        (a.grid, a.n, a.domain, a.wavelet) != (grid, n, first.domain, first.wavelet)
        for a in analyses
    ):
        raise ValueError("the analyses must share one grid, domain and wavelet")
    transform = Transform(n, first.wavelet)
    masks = [a.mask() for a in analyses]
    for _, values in brdfs:
        for channel in to_domain(values, grid, first.domain):
            energy = float(np.sum(channel.astype(np.float64) ** 2))
            if energy == 0.0:
                continue  # an all-zero table says nothing about the corpus's residual
            coeffs = transform.forward(embed(channel, n))
            for k, mask in enumerate(masks):
                kept = np.where(mask, coeffs, np.float32(0.0))
                approx = transform.inverse(kept)[: grid.n_th, : grid.n_td, : grid.n_pd]
                yield k, (channel - approx).astype(np.float64), energy


def residual_energy(brdfs: Iterable[tuple[str, np.ndarray]], cwb: CwbAnalysis) -> np.ndarray:
    """Where the corpus has energy outside the CWB: ``Σ_m,c r_mc(x)² / ‖f_mc‖²``.

    ``r_mc = f_mc − project(f_mc)`` is what the CWB cannot represent of material m, channel c (in
    the analysis domain). A CWB plan that reads a box's mean off one bin errs by ``r`` at that bin,
    so :func:`core.reconstruction.cwb_solve.select_rows` can sample where this is least. Each table
    is normalised by its energy, as the relative error is.

    Parameters
    ----------
    brdfs : iterable of (name, values)
        ``values`` of shape (3, n_th, n_td, n_pd) in 1/sr on ``cwb.grid`` (NaN allowed).
    cwb : CwbAnalysis

    Returns
    -------
    ndarray of float64, shape ``cwb.grid.shape``; 0 at invalid bins.
    """
    return residual_stats(brdfs, [cwb])[0][0]


def residual_mean(brdfs: Iterable[tuple[str, np.ndarray]], cwb: CwbAnalysis) -> np.ndarray:
    """The corpus's mean part outside the CWB, per unit norm: ``mean_m,c r_mc / ‖f_mc‖``.

    The CWB solve takes a material's part outside the CWB to be this prior, scaled to the material,
    rather than 0 (:func:`core.reconstruction.cwb_solve.build_plan`, ``prior``). Parameters and
    result as :func:`residual_energy`.

    Projection onto the CWB is linear, so the mean residual is the residual of the mean
    normalised table: one pass that only sums the corpus, then one transform (not one per
    table, as :func:`residual_stats` needs for the energy).
    """
    grid, n = cwb.grid, cwb.n
    total = np.zeros(grid.shape)
    tables = 0
    for _, values in brdfs:
        for channel in to_domain(values, grid, cwb.domain):
            channel = channel.astype(np.float64)
            energy = float(np.sum(channel**2))
            if energy == 0.0:
                continue  # an all-zero table says nothing about the corpus's residual
            total += channel / np.sqrt(energy)
            tables += 1
    mean = total / max(tables, 1)
    transform = Transform(n, cwb.wavelet)
    coeffs = transform.forward(embed(mean.astype(np.float32), n))
    kept = np.where(cwb.mask(), coeffs, np.float32(0.0))
    approx = transform.inverse(kept)[: grid.n_th, : grid.n_td, : grid.n_pd]
    out = mean - approx.astype(np.float64)
    out[~grid.valid] = 0.0
    return out


def residual_stats(
    brdfs: Iterable[tuple[str, np.ndarray]], analyses: list[CwbAnalysis]
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(:func:`residual_energy`, :func:`residual_mean`) for each analysis, in one pass.

    The analyses must share grid, domain and wavelet (e.g. :func:`analyze_many`'s).
    """
    grid = analyses[0].grid
    energy = [np.zeros(grid.shape) for _ in analyses]
    mean = [np.zeros(grid.shape) for _ in analyses]
    tables = np.zeros(len(analyses))
    for k, r, e in _residuals(brdfs, analyses):
        energy[k] += r**2 / e
        mean[k] += r / np.sqrt(e)
        tables[k] += 1
    out = []
    for k in range(len(analyses)):
        mean[k] /= max(tables[k], 1.0)
        energy[k][~grid.valid] = 0.0
        mean[k][~grid.valid] = 0.0
        out.append((energy[k], mean[k]))
    return out
