"""Unequal-probability sampling: inclusion probabilities and the systematic draw."""

from __future__ import annotations

import numpy as np
import pytest

from core.reconstruction.sampling import inclusion_probabilities, systematic_sample


def test_inclusion_probabilities_sum_to_n_and_take_heavy_rows_for_certain(rng):
    p = rng.uniform(size=500)
    p[:5] = 50.0  # each alone would be drawn more than once
    pi = inclusion_probabilities(p, 40)
    assert pi.sum() == pytest.approx(40) and (pi <= 1).all() and (pi >= 0).all()
    assert (pi[:5] == 1).all()
    ratio = pi[5:] / p[5:]  # the rest in proportion to p
    np.testing.assert_allclose(ratio, ratio[0])
    with pytest.raises(ValueError, match="cannot draw 9 rows from 8"):
        inclusion_probabilities(np.r_[np.ones(8), np.zeros(4)], 9)
    # Every row of p > 0 asked for: those are certain, the zero rows never drawn (no 0/0).
    np.testing.assert_array_equal(inclusion_probabilities([1.0, 3.0, 0.0], 2), [1.0, 1.0, 0.0])
    rows = systematic_sample(np.asarray([1.0, 1.0, 0.0]), rng=rng)
    np.testing.assert_array_equal(rows, [0, 1])


def test_systematic_draw_keeps_each_rows_inclusion_probability():
    p = np.r_[np.zeros(3), np.linspace(0.1, 1.0, 60), [40.0]]
    pi = inclusion_probabilities(p, 12)
    counts = np.zeros(p.size)
    trials = 4000
    for seed in range(trials):
        rows = systematic_sample(pi, rng=np.random.default_rng(seed))
        assert rows.size == 12 and np.unique(rows).size == 12
        assert (np.diff(rows) > 0).all()
        counts[rows] += 1
    assert (counts[:3] == 0).all() and counts[-1] == trials  # never p = 0, always π = 1
    sigma = np.sqrt(trials * pi * (1 - pi)) + 1e-9
    assert np.max(np.abs(counts - trials * pi) / sigma) < 4.5


def test_systematic_draw_is_spread_evenly_along_the_order(rng):
    # Equal probabilities, 1000 rows, 50 draws: exactly one in every run of 20 along the order.
    order = rng.permutation(1000)
    rows = systematic_sample(np.full(1000, 0.05), order=order, rng=rng)
    position = np.argsort(order)[rows]
    np.testing.assert_array_equal(np.bincount(position // 20, minlength=50), np.ones(50))
    # An independent draw has empty and crowded runs.
    free = rng.choice(1000, size=50, replace=False)
    assert np.bincount(free // 20, minlength=50).max() > 1
