"""A small plan built on the spot, so a first measurement needs no plan files.

On a fresh machine the plan folder is empty and the only other choice is dense at MERL's
resolution, which takes hours on the simulated rig. :func:`quick_plan` picks a few well-seen
bins of a 16×16×32 grid at five arm angles of the rig's own geometry: the scan planner then
needs about five arm angles (tens of seconds on the simulated rig).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core import plans
from core.grid import Grid

#: The quick plan's grid: coarse, so a first scan and its reconstruction take seconds.
QUICK_GRID = Grid(16, 16, 32)
#: Arm angles (degrees) whose well-seen bins make the quick plan.
QUICK_ANGLES = (20.0, 45.0, 70.0, 95.0, 120.0)
#: A bin is "well seen" at an arm angle when at least this many sphere pixels land in it.
MIN_PIXELS = 15


def quick_plan(rig: Any = "sim", *, name: str = "quick") -> plans.Plan:
    """Every 4th of the bins each of :data:`QUICK_ANGLES` sees with ≥ :data:`MIN_PIXELS`
    pixels, on :data:`QUICK_GRID` (about 150 bins).

    Parameters
    ----------
    rig : RigConfig or str
        A connected rig's config, or ``"sim"`` / a rig file (its nominal bench).
    name : str, keyword-only
        The plan's name (the session folder is named after it).

    Returns
    -------
    Plan
        Method ``"demo"``, on :data:`QUICK_GRID`.
    """
    from core.acquisition.bench import Bench
    from core.acquisition.binning import SphereGeometry, map_pixels
    from core.acquisition.hdr import binned_camera
    from devices.config import RigConfig, load_rig

    config = rig if isinstance(rig, RigConfig) else load_rig(rig)
    bench = config.geometry.bench()
    geo = SphereGeometry(Bench(binned_camera(bench.camera), bench.sphere, bench.arm))
    picked = []
    for angle in QUICK_ANGLES:
        mapped = map_pixels(geo, bench.arm.light_position(angle), QUICK_GRID)
        u, n = np.unique(mapped.bins, return_counts=True)
        picked.append(u[n >= MIN_PIXELS][::4])
    return plans.Plan(name, "demo", QUICK_GRID, np.unique(np.concatenate(picked)))
