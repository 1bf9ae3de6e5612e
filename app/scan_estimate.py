"""The arm angles and the time of a scan on a rig: one estimate for the CLI, the runner and the GUI.

:func:`schedule_scan` asks :func:`core.acquisition.arm_angles.plan_scan` with what the rig's
config says (its turntable limits and speed, its exposure ladder). The scan runner plans a new
session's arm angles with it, and the GUI's Plan page shows the same schedule before Start, so
the estimate an operator sees is the scan that runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from core.acquisition.arm_angles import ScanSchedule, Timing, plan_scan, schedule_angles
from core.acquisition.bench import Bench
from core.acquisition.binning import BinningOptions
from core.errors import ConfigError
from core.plans import ARM_ANGLES, Plan
from devices.config import RigConfig

#: Samples per bin the planner aims for (``brdflab scan --min-samples``).
MIN_SAMPLES = 4
#: The planner adds arm angles while the best next one adds at least this many bin-samples
#: (``brdflab scan --min-gain``; 1: the whole cover).
MIN_GAIN = 1


def schedule_scan(
    config: RigConfig,
    plan: Plan,
    *,
    bench: Bench | None = None,
    start_deg: float = 0.0,
    exposures_s: Sequence[float] | None = None,
    min_samples: int = MIN_SAMPLES,
    min_gain: int = MIN_GAIN,
    progress: Callable[[int, int], None] | None = None,
) -> ScanSchedule:
    """The arm angles that cover ``plan`` on the rig of ``config``, in sweep order, and their time.

    A photo plan (``plan.data["arm_angles_deg"]``) names its arm angles: they are the scan,
    in one sweep; any other plan's are chosen by the planner's set cover.

    Parameters
    ----------
    config : RigConfig
    plan : Plan
    bench : Bench, keyword-only
        The bench to plan on (a calibrated one); default the config's nominal bench.
    start_deg : float, keyword-only
        Where the arm is (the sweep starts at the nearer end).
    exposures_s : sequence of float, keyword-only
        The bracket of each photo (s); default the rig's exposure ladder.
    min_samples, min_gain : int, keyword-only
        See :func:`core.acquisition.arm_angles.plan_scan`.
    progress : callable(done, total), keyword-only
        Called as candidate arm angles are evaluated.
    """
    geometry = config.geometry
    limits = geometry.limits["turntable"]
    speed = float(config.roles["turntable"].settings.get("speed_deg_s", Timing.speed_deg_s))
    bracket = tuple(float(t) for t in (exposures_s or geometry.exposure_ladder_s))
    timing = Timing(speed_deg_s=speed, exposures_s=bracket)
    bench = bench if bench is not None else geometry.bench()
    if ARM_ANGLES in plan.data:  # a photo plan: its arm angles are the scan
        angles = np.asarray(plan.data[ARM_ANGLES], dtype=np.float64).ravel()
        outside = angles[~np.isfinite(angles) | (angles < limits.low) | (angles > limits.high)]
        if outside.size:
            raise ConfigError(
                f"plan {plan.name} asks for arm angle {float(outside[0])!r}°, outside rig "
                f"{config.name}'s turntable limits [{limits.low:g}, {limits.high:g}]°"
            )
        return schedule_angles(
            bench,
            plan,
            angles,
            min_samples=min_samples,
            start_deg=start_deg,
            timing=timing,
            options=BinningOptions.of_plan(plan),
            progress=progress,
        )
    return plan_scan(
        bench,
        plan,
        limits_deg=(limits.low, limits.high),
        min_samples=min_samples,
        min_gain=min_gain,
        start_deg=start_deg,
        timing=timing,
        progress=progress,
    )
