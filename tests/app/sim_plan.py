"""A tiny plan for scans on the simulated rig: 151 bins of a 16×16×32 grid, five arm angles."""

from __future__ import annotations

import numpy as np

from core import plans
from core.acquisition.bench import Bench
from core.acquisition.binning import SphereGeometry, map_pixels
from core.acquisition.hdr import binned_camera
from core.grid import Grid
from devices.config import load_rig

GRID = Grid(16, 16, 32)


def tiny_plan() -> plans.Plan:
    """Bins that the arm angles 20°, 45°, … see at least 15 times (the planner picks five)."""
    bench = load_rig("sim-small").geometry.bench()
    geo = SphereGeometry(Bench(binned_camera(bench.camera), bench.sphere, bench.arm))
    picked = []
    for angle in (20.0, 45.0, 70.0, 95.0, 120.0):
        mapped = map_pixels(geo, bench.arm.light_position(angle), GRID)
        u, n = np.unique(mapped.bins, return_counts=True)
        picked.append(u[n >= 15][::4])
    return plans.Plan("tiny", "test", GRID, np.unique(np.concatenate(picked)))
