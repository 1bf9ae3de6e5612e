"""Log-mapped PCA (Nielsen, Jensen, Ramamoorthi 2015): basis, plans and reconstruction."""

from __future__ import annotations

import numpy as np
import pytest

from core import metrics, plans
from core.errors import ConfigError
from core.grid import Grid
from core.materials import corpus
from core.materials.models.library import synthetic_materials
from core.reconstruction import pca
from core.reconstruction.reconstruct import reconstruct, sample
from core.tabulate import tabulate

SMALL = Grid(16, 16, 32)  # the conftest ``small_grid``, at module scope
HELD_OUT = "green-two-lobe-a0.0178-0.3138-010"


@pytest.fixture(scope="module")
def small_corpus(tmp_path_factory):
    path = tmp_path_factory.mktemp("c") / "c"
    return corpus.build("synthetic:13", path, exclude=[HELD_OUT], grid=SMALL)


@pytest.fixture(scope="module")
def held_out():
    m = next(m for m in synthetic_materials(13, seed=0) if m.name == HELD_OUT)
    return tabulate(m.eval, SMALL, name=m.name)


def test_basis_is_orthonormal_and_cached(small_corpus):
    b = pca.basis(small_corpus)
    assert b.components.shape == (len(small_corpus) - 1, 3 * int(SMALL.valid.sum()))
    gram = b.components.astype(np.float64) @ b.components.T
    np.testing.assert_allclose(gram, np.eye(gram.shape[0]), atol=1e-4)
    assert np.all(np.diff(b.sigma) <= 0)
    assert pca.basis(small_corpus) is b


def test_mapping_round_trips(small_corpus):
    b = pca.basis(small_corpus)
    f = small_corpus.brdf(3).values.reshape(-1)[b.rows]
    np.testing.assert_allclose(b.inverse(b.forward(f)), f, rtol=1e-4, atol=1e-6)


def test_corpus_member_is_reconstructed_nearly_exactly(small_corpus, rng):
    plan = pca.build_plan(small_corpus, 40, rng=rng)
    assert plan.method == "pca" and plan.n_samples == 120
    assert np.all(plan.channels == plans.ALL_CHANNELS) and SMALL.valid.ravel()[plan.bins].all()
    truth = small_corpus.brdf(5)
    est = reconstruct("pca", sample(truth, plan), plan=plan, corpus=small_corpus, eta=0.0)
    assert metrics.relative_rms(est, truth) < 1e-3


def test_held_out_material_beats_the_corpus_mean(small_corpus, held_out, rng):
    plan = pca.build_plan(small_corpus, 30, swaps=20, rng=rng)
    est = reconstruct("pca", sample(held_out, plan), plan=plan, corpus=small_corpus)
    mean = np.where(SMALL.valid, np.asarray(small_corpus.values).mean(axis=0), np.nan)
    assert metrics.relative_rms(est, held_out) < metrics.relative_rms(mean, held_out)
    assert metrics.log_rmse(est, held_out) < metrics.log_rmse(mean, held_out)


def test_noise_raises_error_gracefully_and_the_prior_shrinks(small_corpus, rng):
    plan = pca.build_plan(small_corpus, 40, rng=rng)
    truth = small_corpus.brdf(2)
    errs = []
    for noise in (0.0, 0.01, 0.05):
        m = sample(truth, plan, noise=noise, rng=np.random.default_rng(7))
        errs.append(metrics.log_rmse(pca.pca_method(m, plan=plan, corpus=small_corpus), truth))
    assert errs[0] < errs[1] < errs[2] < 0.1
    m = sample(truth, plan, noise=0.05, rng=np.random.default_rng(7))
    free = pca.pca_method(m, plan=plan, corpus=small_corpus, eta=0.0)
    prior = pca.pca_method(m, plan=plan, corpus=small_corpus, eta=1.0)
    assert np.linalg.norm(prior.meta["scores"]) < np.linalg.norm(free.meta["scores"])


def test_plan_round_trip(small_corpus, rng, tmp_path):
    plan = pca.build_plan(small_corpus, 12, k=8, mapping="log1p", rng=rng)
    back = plans.load(plan.save(tmp_path / "p.npz"))
    np.testing.assert_array_equal(back.bins, plan.bins)
    assert back.meta["k"] == 8 and back.meta["mapping"] == "log1p" and back.meta["eps"] == 1.0
    truth = small_corpus.brdf(1)
    a = pca.pca_method(sample(truth, plan), plan=plan, corpus=small_corpus)
    b = pca.pca_method(sample(truth, back), plan=back, corpus=small_corpus)
    np.testing.assert_array_equal(a.values, b.values)
    assert a.meta["k"] == 8


def test_options_override_the_plans_and_bad_ones_are_config_errors(small_corpus, rng):
    plan = pca.build_plan(small_corpus, 12, k=8, mapping="log1p", rng=rng)
    m = sample(small_corpus.brdf(1), plan)
    # Another mapping than the plan's takes its own ε (the default), not the plan's (1).
    njr = pca.pca_method(m, plan=plan, corpus=small_corpus, mapping="njr")
    ref = pca.pca_method(m, corpus=small_corpus, mapping="njr", eps=pca.EPS, k=8)
    np.testing.assert_array_equal(njr.values, ref.values)
    with pytest.raises(ConfigError, match="k is a number of components"):
        pca.pca_method(m, plan=plan, corpus=small_corpus, k=0)
    with pytest.raises(ConfigError, match="eta"):
        pca.pca_method(m, plan=plan, corpus=small_corpus, eta=-1.0)
