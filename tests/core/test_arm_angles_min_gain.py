"""The planner's minimum-gain stop: fewer arm angles, the bins left short reported."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from core import plans
from core.acquisition.arm_angles import greedy_cover, plan_scan
from core.errors import ConfigError
from core.grid import Grid

from .scan_rig import sim_bench

GRID = Grid(16, 16, 32)


def test_greedy_cover_stops_below_the_minimum_gain():
    counts = sparse.csr_matrix(
        np.array(
            [
                [4, 4, 4, 0, 0],  # gain 12
                [0, 0, 0, 4, 0],  # gain 4
                [0, 0, 0, 0, 1],  # gain 1
            ]
        )
    )
    need = np.array([4, 4, 4, 4, 4])
    assert greedy_cover(counts, need) == [0, 1, 2]  # default 1: to the end
    assert greedy_cover(counts, need, min_gain=2) == [0, 1]
    assert greedy_cover(counts, need, min_gain=5) == [0]
    assert greedy_cover(counts, need, min_gain=13) == []
    with pytest.raises(ConfigError, match="min_gain"):
        greedy_cover(counts, need, min_gain=0)


def test_plan_scan_with_a_stop_saves_angles_and_reports_short_bins():
    bench = sim_bench()
    plan = plans.dense(GRID)
    full = plan_scan(bench, plan, min_samples=4, step_deg=1.0)
    assert full.short.size == 0 and full.min_gain == 1  # default: today's behaviour
    stopped = plan_scan(bench, plan, min_samples=4, step_deg=1.0, min_gain=20)
    assert len(stopped.angles_deg) < len(full.angles_deg)
    assert stopped.estimated_s < full.estimated_s
    # Exactly the bins whose expected count is below what the candidates could give.
    total = full.expected  # the full cover reaches min(min_samples, total) everywhere
    need = np.minimum(total, 4)
    np.testing.assert_array_equal(stopped.short, stopped.bins[stopped.expected < need])
    assert 0 < stopped.short.size < 0.2 * plan.bins.size
    summary = stopped.summary()
    assert summary["short"] == stopped.short.size and summary["min_gain"] == 20
    # The stop only drops the tail of the same greedy order: its angles are a subset.
    assert set(stopped.angles_deg.tolist()) <= set(full.angles_deg.tolist())
