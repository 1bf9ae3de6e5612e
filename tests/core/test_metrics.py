"""The error metrics of docs/architecture.md: values, invariances, and the bins they use."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core import metrics
from core.brdf import TabulatedBrdf
from core.coords import cosines
from core.errors import ConfigError
from core.grid import Grid
from core.tabulate import tabulate


@pytest.fixture
def truth(small_grid, rng) -> TabulatedBrdf:
    """Random positive values on valid bins, NaN (unmeasured) elsewhere."""
    values = rng.uniform(0.05, 2.0, (3, *small_grid.shape))
    values[:, ~small_grid.valid] = np.nan
    return TabulatedBrdf(values, name="truth")


def test_identical_tables_have_zero_error(truth):
    result = metrics.compare(truth, truth)
    assert result["relative_rms"] == 0.0
    assert result["cosine_weighted_rms"] == 0.0
    assert result["log_rmse"] == 0.0
    assert result["bins"] == int(truth.grid.valid.sum())


def test_one_percent_too_bright_is_one_percent(truth):
    brighter = truth.with_values(truth.values * 1.01)
    assert metrics.relative_rms(brighter, truth) == pytest.approx(0.01, rel=1e-12)
    assert metrics.cosine_weighted_rms(brighter, truth) == pytest.approx(0.01, rel=1e-12)
    per = metrics.relative_rms(brighter, truth, per_channel=True)
    np.testing.assert_allclose(per, 0.01, rtol=1e-12)


def test_relative_metrics_are_scale_invariant(truth, rng):
    estimate = truth.values * rng.uniform(0.9, 1.1, truth.values.shape)
    for metric in (metrics.relative_rms, metrics.cosine_weighted_rms):
        base = metric(estimate, truth.values)
        assert metric(7.5 * estimate, 7.5 * truth.values) == pytest.approx(base, rel=1e-12)


def test_per_channel_sees_only_that_channel(truth):
    values = truth.values.copy()
    values[1] *= 1.05
    per = metrics.relative_rms(values, truth, per_channel=True)
    np.testing.assert_allclose(per, [0.0, 0.05, 0.0], atol=1e-12)


def test_invalid_and_unmeasured_bins_are_ignored(truth, small_grid, rng):
    estimate = truth.values * rng.uniform(0.9, 1.1, truth.values.shape)
    clean = metrics.compare(estimate, truth)
    garbage = estimate.copy()
    garbage[:, ~small_grid.valid] = rng.uniform(-1e6, 1e6, (3, int((~small_grid.valid).sum())))
    assert metrics.compare(garbage, truth) == clean
    # A bin unmeasured in the truth (one channel NaN) drops out, whatever the estimate holds there.
    bin_ = tuple(np.argwhere(small_grid.valid)[5])
    holed = truth.values.copy()
    holed[(1, *bin_)] = np.nan
    wild = estimate.copy()
    wild[(slice(None), *bin_)] = 1e9
    assert metrics.compare(wild, holed)["bins"] == clean["bins"] - 1
    assert metrics.compare(wild, holed) == metrics.compare(estimate, holed)
    # And likewise a NaN in the estimate.
    assert metrics.compare(np.where(np.isnan(holed), np.nan, estimate), truth)["bins"] == (
        clean["bins"] - 1
    )


def test_log_rmse_of_a_constant_log_offset(truth, small_grid):
    delta = 0.1
    c = metrics.cosine_weights(small_grid)
    f = truth.values
    with np.errstate(divide="ignore", invalid="ignore"):
        shifted = np.expm1(np.log1p(f * c) + delta) / c
    estimate = np.where(c > 0, shifted, f)  # where c = 0 both logs are 0: no error possible
    use = metrics.compared_bins(estimate, truth)
    expected = delta * np.sqrt((c[use] > 0).mean())
    assert metrics.log_rmse(estimate, truth) == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(metrics.log_rmse(estimate, truth, per_channel=True), expected)


def test_log_rmse_clips_negative_estimates(truth):
    negative = truth.with_values(-truth.values)
    zero = truth.with_values(np.zeros_like(truth.values))
    assert metrics.log_rmse(negative, truth) == metrics.log_rmse(zero, truth)


def test_cosine_weighting_discounts_grazing_errors(small_grid):
    ones = tabulate(lambda wi, wo: np.ones((len(wi), 3)), small_grid)
    c = np.where(small_grid.valid, metrics.cosine_weights(small_grid), np.nan)
    grazing = np.unravel_index(np.nanargmin(np.where(c > 0, c, np.nan)), c.shape)
    normal = np.unravel_index(np.nanargmax(c), c.shape)
    errors = {}
    for where in (grazing, normal):
        values = ones.values.copy()
        values[(slice(None), *where)] *= 1.1
        errors[where] = (
            metrics.relative_rms(values, ones),
            metrics.cosine_weighted_rms(values, ones),
        )
    assert errors[grazing][0] == pytest.approx(errors[normal][0], rel=1e-12)
    assert errors[grazing][1] < 0.2 * errors[normal][1]


def test_cosine_weights_are_cached_read_only_and_at_tabulation_positions(small_grid):
    w = metrics.cosine_weights(small_grid)
    assert w is metrics.cosine_weights(Grid(16, 16, 32))
    assert not w.flags.writeable
    cos_i, cos_o = cosines(*small_grid.mesh())
    np.testing.assert_allclose(w, np.clip(cos_i, 0, None) * np.clip(cos_o, 0, None))
    assert w.min() >= 0.0
    assert w.max() <= 1.0


def test_compare_result_is_json_and_complete(truth):
    result = json.loads(json.dumps(metrics.compare(truth.values * 1.02, truth)))
    for key in ("bins", "relative_rms", "cosine_weighted_rms", "log_rmse"):
        assert key in result
    assert set(result["per_channel"]) == {"relative_rms", "cosine_weighted_rms", "log_rmse"}
    assert all(len(v) == 3 for v in result["per_channel"].values())


def test_black_truth_has_no_scale(small_grid):
    zero = np.zeros((3, *small_grid.shape))
    assert metrics.relative_rms(zero, zero) == 0.0
    assert metrics.relative_rms(zero + 1.0, zero) == np.inf


def test_mismatched_or_malformed_tables_are_config_errors(truth, small_grid):
    other = np.ones((3, 8, 8, 16))
    with pytest.raises(ConfigError, match="grids differ"):
        metrics.compare(other, truth)
    with pytest.raises(ConfigError, match="shape"):
        metrics.relative_rms(np.ones((8, 8, 16)), other)
    with pytest.raises(ConfigError, match="no bin"):
        metrics.log_rmse(np.full((3, *small_grid.shape), np.nan), truth)
