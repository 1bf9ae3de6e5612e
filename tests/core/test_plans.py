"""Plan files and the plan folder."""

from __future__ import annotations

import numpy as np
import pytest

from core import plans
from core.brdf import TabulatedBrdf
from core.errors import ConfigError, FormatError
from core.reconstruction.reconstruct import reconstruct, sample


def test_round_trip_with_channels_data_and_meta(tmp_path, small_grid):
    p = plans.Plan(
        "x",
        "lincomb",
        small_grid,
        bins=[5, 7, 9],
        channels=[0, -1, 2],
        data={"rows": np.arange(3)},
        meta={"corpus": "abc", "n": 3},
    )
    assert p.n_samples == 5
    back = plans.load(p.save(tmp_path / "x.npz"))
    assert (back.name, back.method, back.grid) == ("x", "lincomb", small_grid)
    np.testing.assert_array_equal(back.bins, [5, 7, 9])
    np.testing.assert_array_equal(back.channels, [0, -1, 2])
    np.testing.assert_array_equal(back.data["rows"], [0, 1, 2])
    assert back.meta["corpus"] == "abc" and "created" in back.meta
    mask = back.channel_mask().reshape(3, -1)
    assert mask.sum() == 5 and mask[0, 5] and not mask[1, 5] and mask[:, 7].all()


def test_bad_plans_are_refused(tmp_path, small_grid):
    with pytest.raises(ValueError, match="outside"):
        plans.Plan("x", "dense", small_grid, bins=[small_grid.size])
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(FormatError, match=r"not a plan file \(not an \.npz archive\)"):
        plans.load(junk)
    np.savez(tmp_path / "other.npz", a=np.arange(3))
    with pytest.raises(FormatError, match="missing bins"):
        plans.load(tmp_path / "other.npz")


def test_names_resolve_in_the_plan_folder(tmp_path, small_grid, monkeypatch):
    monkeypatch.setenv("BRDFLAB_PLANS", str(tmp_path))
    plans.dense(small_grid, name="everything").save(tmp_path / "everything.npz")
    assert plans.resolve("everything") == tmp_path / "everything.npz"
    assert [p.stem for p in plans.list_plans()] == ["everything"]
    with pytest.raises(ConfigError, match="plans there: everything"):
        plans.resolve("nothing")


def test_dense_plan_and_pullpush_reproduce_a_fully_measured_table(small_grid, rng):
    values = np.where(small_grid.valid, rng.uniform(0.1, 1, (3, *small_grid.shape)), np.nan)
    truth = TabulatedBrdf(values)
    dense = plans.dense(small_grid)
    assert dense.bins.size == small_grid.valid.sum()
    out = reconstruct("pullpush", sample(truth, dense))
    v = small_grid.valid
    np.testing.assert_allclose(out.values[:, v], truth.values[:, v])


def test_sampling_noise_is_multiplicative_and_seeded(small_grid):
    truth = TabulatedBrdf(np.where(small_grid.valid, 2.0, np.nan) * np.ones((3, 1, 1, 1)))
    dense = plans.dense(small_grid)
    a = sample(truth, dense, noise=0.02, rng=np.random.default_rng(1))
    b = sample(truth, dense, noise=0.02, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(a.values, b.values)
    rel = a.values[:, small_grid.valid] / 2.0 - 1.0
    assert abs(rel.std() - 0.02) < 0.002 and abs(rel.mean()) < 0.002
