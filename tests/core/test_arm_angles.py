"""Scan planner: coverage prediction, greedy cover, monotonic sweep, unreachable bins, time."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from core import plans
from core.acquisition.arm_angles import (
    Timing,
    candidate_angles,
    coverage,
    greedy_cover,
    plan_scan,
    reach,
)
from core.acquisition.bench import Bench
from core.acquisition.binning import SphereGeometry, map_pixels
from core.acquisition.hdr import binned_camera
from core.grid import Grid

from .scan_rig import sim_bench

GRID = Grid(16, 16, 32)


@pytest.fixture(scope="module")
def bench() -> Bench:
    return sim_bench()


def test_greedy_cover_multicover_picks_fewest_rows():
    counts = sparse.csr_matrix(
        np.array(
            [
                [1, 1, 0, 0],
                [2, 2, 2, 0],
                [0, 0, 1, 3],
                [0, 0, 0, 0],
            ]
        )
    )
    assert greedy_cover(counts, np.array([2, 2, 2, 2])) == [1, 2]
    assert greedy_cover(counts, np.array([3, 0, 0, 0])) == [1, 0]
    assert greedy_cover(counts, np.zeros(4)) == []


def test_schedule_covers_the_plan_as_predicted(bench):
    plan = plans.dense(GRID)
    s = plan_scan(bench, plan, min_samples=4, step_deg=2.0)
    assert np.all(np.diff(s.angles_deg) > 0) or np.all(np.diff(s.angles_deg) < 0)  # one sweep
    reachable = ~np.isin(s.bins, s.unreachable) & ~np.isin(s.bins, s.undersampled)
    assert np.all(s.expected[reachable] >= 4)
    assert 5 <= len(s.angles_deg) <= len(candidate_angles(-170.0, 170.0, step_deg=2.0))
    # Check the prediction against a direct mapping at the chosen angles.
    geo = SphereGeometry(Bench(binned_camera(bench.camera), bench.sphere, bench.arm))
    seen = np.zeros(GRID.size, dtype=np.int64)
    for a in s.angles_deg:
        np.add.at(seen, map_pixels(geo, bench.arm.light_position(a), GRID).bins, 1)
    np.testing.assert_array_equal(seen[s.bins], s.expected)
    assert s.estimated_s > len(s.angles_deg) * Timing().per_angle_s()


def test_unreachable_bins_are_reported(bench):
    # θd bins near 90° need the light behind the sphere, past the soft limits; θd near 0 needs
    # the light in front of the lens, where its housing hides the sphere.
    plan = plans.dense(GRID)
    s = plan_scan(bench, plan, limits_deg=(-170.0, 170.0), step_deg=2.0, min_samples=1)
    _, i_td, _ = GRID.unravel(s.unreachable)
    assert s.unreachable.size > 0
    assert np.any(i_td == GRID.n_td - 1) and np.any(i_td == 0)
    narrow = plan_scan(bench, plan, limits_deg=(20.0, 60.0), step_deg=2.0, min_samples=1)
    assert narrow.unreachable.size > s.unreachable.size
    assert np.all((narrow.angles_deg >= 20.0) & (narrow.angles_deg <= 60.0))


def test_a_sparse_plan_needs_few_angles(bench):
    dense = plans.dense(GRID)
    counts, bins = coverage(bench, dense, candidate_angles(10.0, 170.0, step_deg=2.0))
    seen = bins[np.asarray(counts.sum(axis=0)).ravel() > 0]
    plan = plans.Plan("few", "lincomb", GRID, seen[::40])
    s = plan_scan(bench, plan, min_samples=1, step_deg=2.0)
    assert s.unreachable.size == 0 and np.all(s.expected >= 1)
    assert len(s.angles_deg) < len(plan_scan(bench, dense, min_samples=1, step_deg=2.0).angles_deg)


def test_planning_reports_progress_and_an_exception_from_it_aborts(bench):
    plan = plans.dense(GRID)
    seen = []
    s = plan_scan(
        bench, plan, step_deg=5.0, progress=lambda done, total: seen.append((done, total))
    )
    n = len(candidate_angles(-170.0, 170.0, step_deg=5.0))
    assert seen == [(i, n) for i in range(1, n + 1)] and len(s.angles_deg) > 0

    class Stop(Exception):
        pass

    def abort_at_three(done, total):
        if done == 3:
            raise Stop

    with pytest.raises(Stop):
        plan_scan(bench, plan, step_deg=5.0, progress=abort_at_three)


def test_reach_is_what_a_scan_planned_for_it_covers(bench):
    near = reach(bench, GRID, min_samples=4)
    assert near.any() and not (near & ~GRID.valid).any()
    # Nothing above the grazing limit: θd bins whose upper edge passes acos(0.2) = 78.5°.
    upper = (np.arange(GRID.n_td) + 1) / GRID.n_td * 90.0
    assert not near[:, upper > 78.5, :].any() and near[:, upper <= 78.5, :].any()
    sched = plan_scan(bench, plans.Plan("r", "test", GRID, np.flatnonzero(near)), min_samples=4)
    assert sched.unreachable.size == 0 and np.all(sched.expected >= 4)
    loose = reach(bench, GRID, min_samples=1)
    assert np.all(loose[near]) and loose.sum() > near.sum()
