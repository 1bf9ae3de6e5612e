# ruff: noqa: E402  (BLAS is held to one thread before numpy is imported)
"""Time each stage of one photo of a scan, and the size of what a session keeps of it.

Run: ``.venv/bin/python benchmarks/bench_photo.py [RIG ...]`` (default ``sim-small sim``; a
rig is a shipped name or a ``.toml`` path). For each rig, one arm angle (40°) photographed
with the rig's exposure ladder by its simulated camera, the stages a scan runs in turn:

- render: the simulated camera's noise-free picture (once per bracket) and its sensor noise
  (once per frame);
- DNG write, rawpy decode (every frame), HDR merge (merge and 2×2 binning: the compiled pass a
  scan runs, beside the numpy path), EXR write;
- binning: every usable pixel to (θh, θd, φd) bins on the MERL grid and BRDF values
  (:func:`core.acquisition.binning.brdf_samples`), beside binning only a plan's bins (a
  random plan of 69,000 bins, the size of the paper's CWB plan), which is what the scan kept
  before it kept every bin;
- samples write: ``samples/aNNNN.npz`` as a session writes it (its size on disk);
- accumulate: the running count/sum/sum² of the live preview (on a fresh accumulator, so
  this includes zeroing three MERL-grid arrays).

Best of ``--repeat`` (default 3) after a warm-up (the compiled kernel's first call), with the
machine's load average. The one-time setup (the sphere's geometry, the camera's ray trace) is
printed apart. Asserts nothing.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads its BLAS

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from timing import best_of

from core import plans
from core.acquisition.bench import Bench
from core.acquisition.binning import Accumulator, SphereGeometry, brdf_samples
from core.acquisition.hdr import (
    NoiseModel,
    bin_rgb,
    binned_camera,
    merge_binned,
    merge_bracket,
    read_raw,
    write_exr,
)
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.session import Session
from core.grid import MERL_GRID
from devices.cameras.dng import write_dng
from devices.config import load_rig

ANGLE_DEG = 40.0
PLAN_BINS = 69_000


def _plan(grid) -> plans.Plan:
    dense = plans.dense(grid)
    rng = np.random.default_rng(0)
    pick = np.sort(rng.choice(dense.bins.size, size=PLAN_BINS, replace=False))
    return plans.Plan("cwb-sized", "cwb", grid, dense.bins[pick])


def bench_rig(rig_name: str, repeat: int, folder: Path) -> None:
    rig = load_rig(rig_name)
    camera = rig.build("camera")
    camera.link(arm_angle=lambda: ANGLE_DEG)
    camera.connect()
    exposures = list(rig.geometry.exposure_ladder_s)
    cam = camera.bench.camera
    print(
        f"\n== rig {rig.name}: {cam.width}×{cam.height} ({cam.width * cam.height / 1e6:.1f} Mpx), "
        f"{len(exposures)}-frame bracket {exposures} s, arm {ANGLE_DEG:g}°"
    )
    t = time.perf_counter()
    camera.radiance_mosaic(ANGLE_DEG)  # traces the sphere's rays once, as a scan's first photo
    first = time.perf_counter() - t
    bench = camera.bench
    t = time.perf_counter()
    geometry = SphereGeometry(Bench(binned_camera(bench.camera), bench.sphere, bench.arm))
    setup = time.perf_counter() - t
    print(
        f"setup (once a session): camera ray trace + first render {first:.2f} s, "
        f"binning geometry {setup:.2f} s ({len(geometry):,} usable pixels)"
    )
    meta = camera.metadata()
    noise = NoiseModel.from_metadata(meta)
    sensor = camera.sensor
    rng = np.random.default_rng(0)

    def render() -> list[np.ndarray]:
        camera._cache = None
        mosaic = camera.radiance_mosaic(ANGLE_DEG)
        return [sensor.expose(mosaic * (camera.responsivity * t), rng) for t in exposures]

    raws = render()
    paths = [folder / f"a0000_{i}.dng" for i in range(len(exposures))]

    def dng_write() -> None:
        for p, raw, t in zip(paths, raws, exposures, strict=True):
            write_dng(
                p,
                raw,
                exposure_s=t,
                black_level=sensor.black_level,
                white_level=sensor.white_level,
                cfa=camera.cfa,
            )

    dng_write()
    frames = [read_raw(p, exposure_s=t) for p, t in zip(paths, exposures, strict=True)]

    def decode() -> None:
        for p, t in zip(paths, exposures, strict=True):
            read_raw(p, exposure_s=t)

    def merge_numpy() -> np.ndarray:
        return bin_rgb(merge_bracket(frames, noise=noise), frames[0].colours)

    def merge() -> np.ndarray:
        return merge_binned(frames, noise=noise)  # what a scan runs (compiled when it can)

    radiance = merge()  # warm-up: compiles
    exr = folder / "a0000.exr"
    grid = MERL_GRID
    light = bench.arm.light_position(ANGLE_DEG)
    # A scale that puts the values near BRDF units (the white reference's, roughly).
    cal = RadiometricScale(np.full(3, float(np.nanmax(radiance)) * 2e5))
    keep = _plan(grid).bin_mask().ravel()
    every = brdf_samples(radiance, geometry, light, grid, cal)  # warm-up: compiles
    planned = brdf_samples(radiance, geometry, light, grid, cal, keep_bins=keep)
    session = Session.create(
        folder / "session",
        bench=bench,
        plan=plans.dense(grid),
        angles_deg=[ANGLE_DEG],
        exposures_s=exposures,
        calibration=cal,
    )
    stages = [
        ("render (sim camera)", render),
        ("DNG write", dng_write),
        ("rawpy decode", decode),
        ("HDR merge, numpy path", merge_numpy),
        ("HDR merge", merge),
        ("EXR write", lambda: write_exr(exr, radiance)),
        ("binning, plan bins only", lambda: brdf_samples(radiance, geometry, light, grid, cal,
                                                         keep_bins=keep)),
        ("binning, every bin", lambda: brdf_samples(radiance, geometry, light, grid, cal)),
        ("samples write, every bin", lambda: session.write_samples(0, every, angle_deg=40.0)),
        ("accumulate (live preview)", lambda: Accumulator(grid).add(every)),
    ]  # fmt: skip
    total = processing = 0.0
    for name, fn in stages:
        secs = best_of(fn, repeat)
        if name not in ("binning, plan bins only", "HDR merge, numpy path"):
            total += secs
            if name not in ("render (sim camera)", "DNG write"):
                processing += secs
        print(f"  {name:<28} {secs:8.3f} s")
    print(f"  {'processing (decode → samples)':<28} {processing:8.3f} s   (target ≤ 1 s at 5 Mpx)")
    print(f"  {'one photo (every bin)':<28} {total:8.3f} s")
    sizes = {p.suffix: p.stat().st_size for p in (paths[0], exr)}
    samples_file = session.folder / "samples" / "a0000.npz"
    session.write_samples(0, planned, angle_deg=40.0)
    planned_size = samples_file.stat().st_size
    session.write_samples(0, every, angle_deg=40.0)
    every_size = samples_file.stat().st_size
    n_every, n_plan = len(every.bins), len(planned.bins)
    print(
        f"  sizes: DNG {sizes['.dng'] / 1e6:.2f} MB a frame, EXR {sizes['.exr'] / 1e6:.2f} MB; "
        f"samples {n_plan:,} in plan bins → {planned_size / 1e6:.3f} MB, "
        f"{n_every:,} in {np.unique(every.bins).size:,} bins (every bin) → "
        f"{every_size / 1e6:.3f} MB ({every_size / max(n_every, 1):.1f} B a sample)"
    )
    camera.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rigs", nargs="*", default=["sim-small", "sim"])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    for rig in args.rigs:
        with tempfile.TemporaryDirectory() as tmp:
            bench_rig(rig, args.repeat, Path(tmp))


if __name__ == "__main__":
    main()
