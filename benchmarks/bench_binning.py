# ruff: noqa: E402  (BLAS is held to one thread before numpy is imported)
"""Throughput of bin filling: sphere pixels → (θh, θd, φd) bins and BRDF values → accumulators.

Run: ``.venv/bin/python benchmarks/bench_binning.py [SPHERE_PX]``. A camera whose binned
image shows the sphere ``SPHERE_PX`` pixels across (default 1600, a 24 MP raw binned 2×2),
one thread (BLAS is held to one: the mapping's dot products are two small matrix
products). Prints pixels per second for mapping alone, samples (mapping + f = L/(E·k)),
accumulation alone, the whole chain (samples + accumulation) and the fused chain
(``Accumulator.add_image``) on the MERL grid, best of 7, with the machine's load average,
for the numpy path (``BRDFLAB_NUMBA=0``) and the compiled kernel (after its compile, whose
time it prints); the target is ≥ 20 M px/s per core. Asserts nothing.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads its BLAS

import sys
import time

import numpy as np
from timing import best_of

from core.acquisition import binning
from core.acquisition.bench import nominal_bench
from core.acquisition.binning import Accumulator, SphereGeometry, brdf_samples, map_pixels
from core.acquisition.radiometry import RadiometricScale
from core.grid import MERL_GRID


def main() -> None:
    across = int(sys.argv[1]) if len(sys.argv) > 1 else 1600
    distance, diameter = 1000.0, 25.4
    f = across * distance / diameter
    size = across + 40
    bench = nominal_bench(
        sphere_diameter_mm=diameter,
        camera_distance_mm=distance,
        light_arm_radius_mm=600.0,
        light_arm_axis=(0.0, 1.0, 0.0),
        fx=f,
        fy=f,
        cx=(size - 1) / 2,
        cy=(size - 1) / 2,
        width=size,
        height=size,
    )
    t = time.perf_counter()
    geo = SphereGeometry(bench)
    print(f"sphere geometry: {len(geo):,} usable pixels in {time.perf_counter() - t:.2f} s")
    grid = MERL_GRID
    light = bench.arm.light_position(40.0)
    rng = np.random.default_rng(0)
    image = rng.uniform(0.1, 1.0, (size, size, 3)).astype(np.float32)
    cal = RadiometricScale(np.array([1.0, 1.1, 0.9]))
    n = len(geo)
    lit = len(map_pixels(geo, light, grid).bins)
    print(f"arm angle 40°: {lit:,} of {n:,} pixels lit")
    for path, env in (("numpy path (BRDFLAB_NUMBA=0)", "0"), ("compiled kernel (numba)", "1")):
        os.environ["BRDFLAB_NUMBA"] = env
        if env == "1" and binning._kernel() is None:
            print(f"{path}: numba does not import, skipped")
            continue
        _time_path(path, geo, light, grid, image, cal, n=n, lit=lit, compile_first=env == "1")


def _time_path(path, geo, light, grid, image, cal, *, n: int, lit: int, compile_first: bool):
    """Print the five timings of the path ``BRDFLAB_NUMBA`` selects now."""
    if compile_first:
        t = time.perf_counter()
        samples = brdf_samples(image, geo, light, grid, cal)
        t_fill = time.perf_counter() - t
        t = time.perf_counter()
        Accumulator(grid).add(samples)
        t_scatter = time.perf_counter() - t
        print(f"compile at first use: samples {t_fill:.2f} s, accumulation {t_scatter:.2f} s")
    acc = Accumulator(grid)
    samples = brdf_samples(image, geo, light, grid, cal)
    load = os.getloadavg()
    t_map = best_of(lambda: map_pixels(geo, light, grid), repeat=7)
    t_samples = best_of(lambda: brdf_samples(image, geo, light, grid, cal), repeat=7)
    t_acc = best_of(lambda: acc.add(samples), repeat=7)
    t_all = best_of(lambda: acc.add(brdf_samples(image, geo, light, grid, cal)), repeat=7)
    t_fused = best_of(lambda: acc.add_image(image, geo, light, cal), repeat=7)
    load_after = os.getloadavg()
    print(
        f"{path}: load average {load[0]:.2f} before, {load_after[0]:.2f} after "
        f"({os.cpu_count()} CPUs)"
    )
    for what, secs in (
        ("mapping (bins + irradiance)", t_map),
        ("samples (mapping + f = L/(E·k))", t_samples),
        ("accumulation (count, sum, sum²)", t_acc),
        ("whole chain (samples + accumulation)", t_all),
        ("fused chain (Accumulator.add_image)", t_fused),
    ):
        print(
            f"  {what:38s} {secs * 1e3:8.1f} ms  {n / secs / 1e6:6.1f} M px/s (sphere)"
            f"  {lit / secs / 1e6:6.1f} M px/s (lit)"
        )


if __name__ == "__main__":
    main()
