"""What every reconstruction guarantees, whatever the method: a BRDF (never negative) that a
MERL file stores whole, the measurement's provenance, and clear errors on empty input."""

from __future__ import annotations

import numpy as np
import pytest

from core import merl, metrics, plans
from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.grid import Grid
from core.materials import corpus
from core.materials.models.registry import parse_spec
from core.reconstruction import lincomb
from core.reconstruction.cwb import _cos_weight as cos_weight
from core.reconstruction.cwb import from_domain, to_domain
from core.reconstruction.reconstruct import METHODS, reconstruct, sample
from core.tabulate import tabulate

SMALL = Grid(16, 16, 32)


@pytest.fixture(scope="module")
def corpora(tmp_path_factory):
    """The synthetic corpus, and the same without two of its materials (held out)."""
    root = tmp_path_factory.mktemp("c")
    whole = corpus.build("synthetic:12", root / "whole", grid=SMALL)
    held = [whole.names[5], whole.names[8]]
    return whole, corpus.build("synthetic:12", root / "rest", grid=SMALL, exclude=held)


def test_reconstructions_are_clipped_at_zero_and_survive_a_merl_file(corpora, tmp_path):
    whole, rest = corpora
    plan = lincomb.build_plan(rest, 200, model="tables-squared", rng=np.random.default_rng(0))
    truth = whole.brdf(5)
    measured = sample(truth, plan)
    raw = METHODS["lincomb"](measured, plan=plan, corpus=rest)
    est = reconstruct("lincomb", measured, plan=plan, corpus=rest)
    valid = SMALL.valid
    negative = int(np.count_nonzero(valid & (raw.values < 0)))
    assert negative > 0  # a held-out material makes the combination dip below 0 somewhere
    assert est.meta["negatives_clipped"] == negative
    assert np.all(est.values[:, valid] >= 0)
    # Clipping can only bring a non-negative truth closer.
    assert metrics.relative_rms(est, truth) <= metrics.relative_rms(raw, truth)
    back = merl.load(merl.save(est, tmp_path / "e.binary"))
    assert np.all(np.isfinite(back.values[:, valid]))  # no bin turned into "unmeasured"
    assert est.meta["plan"] == plan.name  # the measurement's provenance is kept


def test_cosine_and_log_domains_leave_no_hole_at_valid_bins():
    grid = Grid()  # MERL: 45 valid bins have cos θi·cos θo = 0 at their tabulation position
    rng = np.random.default_rng(4)
    f = rng.uniform(0.1, 2.0, (3, *grid.shape)).astype(np.float32)
    w = cos_weight(grid)
    holes = np.argwhere(grid.valid & (w <= 1e-6))
    assert len(holes) == 45
    for domain in ("cosine", "log"):
        back = from_domain(to_domain(f, grid, domain), grid, domain)
        assert np.all(np.isfinite(back[:, grid.valid])), domain
        assert np.all(np.isnan(back[:, ~grid.valid]))
        known = grid.valid & (w > 1e-6)
        np.testing.assert_allclose(back[:, known], f[:, known], rtol=1e-4)
        for i, j, k in holes:  # the nearest known bin below in θd, same θh and φd
            below = max(jj for jj in range(j) if w[i, jj, k] > 1e-6)
            np.testing.assert_allclose(back[:, i, j, k], f[:, i, below, k], rtol=1e-4)


def test_pullpush_refuses_empty_channels_instead_of_inventing_them():
    rng = np.random.default_rng(3)
    values = np.where(SMALL.valid, rng.uniform(0.1, 1.0, (3, *SMALL.shape)), np.nan)
    keep = rng.random(SMALL.shape) < 0.2
    measured = np.where(keep, values, np.nan)
    measured[2] = np.nan
    with pytest.raises(ConfigError, match="nothing measured in channel B"):
        reconstruct("pullpush", TabulatedBrdf(measured, name="m"))
    with pytest.raises(ConfigError, match="nothing measured"):
        reconstruct("pullpush", TabulatedBrdf(np.full_like(values, np.nan), name="m"))


def test_a_misspelled_option_is_refused_not_dropped():
    """Every method ignores the options of the others, so a misspelling no method takes would
    otherwise change nothing and say nothing (``peak_gap_windows`` for ``gap_windows``)."""
    rng = np.random.default_rng(4)
    values = np.where(SMALL.valid, rng.uniform(0.1, 1.0, (3, *SMALL.shape)), np.nan)
    measured = TabulatedBrdf(np.where(rng.random(SMALL.shape) < 0.5, values, np.nan), name="m")
    with pytest.raises(
        ConfigError, match=r"unknown reconstruction option 'peak_gap_windows'.*gap_windows"
    ):
        reconstruct("footprint-fit", measured, peak_gap_windows=2.0)
    # an option of another method is fine: callers pass every method the same ones
    out = reconstruct("pullpush", measured, gap_windows=2.0)
    assert np.isfinite(out.values[:, SMALL.valid]).all()


def test_pullpush_weighs_a_bin_by_its_samples():
    """A bin one pixel fell in is blended with its neighbours; a well-sampled one is kept."""
    smooth = np.where(SMALL.valid, 0.3, np.nan) * np.ones((3, 1, 1, 1))
    rng = np.random.default_rng(11)
    keep = SMALL.valid & (rng.random(SMALL.shape) < 0.5)
    i, j, k = np.argwhere(keep)[len(np.argwhere(keep)) // 2]
    measured = np.where(keep, smooth, np.nan)
    measured[:, i, j, k] = 3.0  # an outlier
    counts = np.where(keep, 9, 0)
    m = TabulatedBrdf(measured, name="m")
    for n_outlier, kept in ((9, True), (1, False)):
        counts[i, j, k] = n_outlier
        out = reconstruct("pullpush", m, counts=counts).values
        if kept:  # trusted fully: interpolated through
            np.testing.assert_allclose(out[:, i, j, k], 3.0, rtol=1e-6)
        else:  # a quarter trusted: pulled most of the way towards its neighbours
            assert np.all(out[:, i, j, k] < 1.5)
            assert np.all(out[:, i, j, k] > 0.3)
        others = keep.copy()
        others[i, j, k] = False
        np.testing.assert_allclose(out[:, others], 0.3, rtol=1e-6)  # 9 samples: kept
    # Without counts every measured bin is trusted, as before.
    np.testing.assert_allclose(reconstruct("pullpush", m).values[:, i, j, k], 3.0, rtol=1e-6)
    with pytest.raises(ConfigError, match="counts of shape"):
        reconstruct("pullpush", m, counts=np.ones(7))
    with pytest.raises(ConfigError, match="full_count"):
        reconstruct("pullpush", m, counts=counts, full_count=0.5)


def test_sampling_noise_must_not_be_negative():
    truth = TabulatedBrdf(np.where(SMALL.valid, 0.5, np.nan) * np.ones((3, 1, 1, 1)), name="t")
    with pytest.raises(ConfigError, match="noise"):
        sample(truth, plans.dense(SMALL), noise=-0.5, rng=np.random.default_rng(0))


@pytest.mark.parametrize(
    ("model", "n", "factor"), [("tables-squared", 120, 0.85), ("tables", 60, 0.95)]
)
def test_lincomb_fits_every_channel_a_scan_measured_at_the_plans_bins(corpora, model, n, factor):
    whole, rest = corpora
    plan = lincomb.build_plan(rest, n, model=model, rng=np.random.default_rng(1))
    every_channel = plans.Plan("scan", "lincomb", SMALL, np.unique(plan.bins))
    for held_out in (5, 8):
        truth = whole.brdf(held_out)
        drawn = sample(truth, plan)  # what `evaluate` gives: the plan's (bin, channel) rows
        scanned = sample(truth, every_channel)  # what a scan gives: R, G and B at those bins
        a = reconstruct("lincomb", drawn, plan=plan, corpus=rest)
        b = reconstruct("lincomb", scanned, plan=plan, corpus=rest)
        assert a.meta["rows"] == n and b.meta["rows"] == 3 * every_channel.bins.size
        assert metrics.relative_rms(b, truth) < factor * metrics.relative_rms(a, truth)


def test_a_reconstruction_holds_a_value_wherever_a_valid_direction_pair_lands(rng):
    """As a tabulated material does: no lookup of a valid pair reads 'unmeasured' (−1 in a
    MERL file), although the near-horizon bins that only their edges reach are not 'valid'."""
    grid = Grid(16, 16, 32)
    truth = tabulate(parse_spec("ggx(roughness=0.3)").eval, grid)
    measured = sample(truth, plans.dense(grid))
    out = reconstruct("pullpush", measured)
    edge_only = grid.reachable & ~grid.valid
    assert edge_only.sum() > 0
    assert np.all(np.isfinite(out.values[:, grid.reachable]))
    assert np.all(np.isnan(out.values[:, ~grid.reachable]))
    # Each takes the nearest valid bin below it in θd.
    i, j, k = (a[0] for a in np.nonzero(edge_only))
    below = max(jj for jj in range(j) if grid.valid[i, jj, k])
    np.testing.assert_array_equal(out.values[:, i, j, k], out.values[:, i, below, k])
    n = 20000
    wi, wo = (d / np.linalg.norm(d, axis=1, keepdims=True) for d in rng.normal(size=(2, n, 3)))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    assert np.all(np.isfinite(out.eval(wi, wo)))
