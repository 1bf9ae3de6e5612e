"""Linear combination of corpus BRDFs: row selection, the two models, plans and fitting."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli.main import main
from core import compiled, metrics, plans
from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.grid import Grid
from core.materials import corpus
from core.reconstruction import lincomb, tables_prior
from core.reconstruction.lincomb_fit import fit
from core.reconstruction.lincomb_rows import _unit_rows, condition, select_rows
from core.reconstruction.reconstruct import reconstruct, sample
from core.reconstruction.sampling import inclusion_probabilities


@pytest.fixture
def corpus_matrix(rng):
    # A peaky corpus: a few rows are orders of magnitude larger, like a specular peak.
    P = rng.lognormal(size=(4000, 12))
    P[:40] *= 1e3
    return P


def test_swaps_lower_the_condition_number(corpus_matrix, rng):
    seen = []
    rows = select_rows(
        corpus_matrix, 60, swaps=150, rng=rng, progress=lambda d, t, c: seen.append(c)
    )
    assert rows.shape == (60,) and np.unique(rows).size == 60
    assert seen == sorted(seen, reverse=True)  # swaps are kept only when they help
    start = condition(_unit_rows(corpus_matrix[np.random.default_rng(0).choice(4000, 60)]))
    assert condition(_unit_rows(corpus_matrix[rows])) < start


def test_fit_recovers_exact_combination(corpus_matrix, rng):
    c_true = rng.uniform(-0.5, 1.0, 12)
    rows = select_rows(corpus_matrix, 40, swaps=50, rng=rng)
    X = corpus_matrix[rows]
    np.testing.assert_allclose(fit(X, X @ c_true), c_true, rtol=1e-8)
    ridge = fit(X, X @ c_true, ridge=1e-12)
    np.testing.assert_allclose(ridge, c_true, rtol=1e-3)


def test_ridge_shrinks_noisy_fits(corpus_matrix, rng):
    X = corpus_matrix[rng.choice(4000, 30, replace=False)]
    b = X @ np.ones(12) + rng.normal(scale=5.0, size=30)
    assert np.linalg.norm(fit(X, b, ridge=1.0)) < np.linalg.norm(fit(X, b))


def test_too_few_rows_is_an_error(corpus_matrix, rng):
    with pytest.raises(ValueError, match="at least as many rows"):
        select_rows(corpus_matrix, 5, rng=rng)


# -- plans and the reconstruction method on a small synthetic corpus ------------------------------

SMALL = Grid(16, 16, 32)  # the conftest ``small_grid``, at module scope


@pytest.fixture(scope="module")
def small_corpus(tmp_path_factory):
    return corpus.build("synthetic:12", tmp_path_factory.mktemp("c") / "c", grid=SMALL)


def _combination(corp, c: np.ndarray) -> TabulatedBrdf:
    values = c @ np.asarray(corp.values, dtype=np.float64).reshape(len(corp), -1)
    values = np.where(corp.grid.valid, values.reshape(3, *corp.grid.shape), np.nan)
    return TabulatedBrdf(values, name="mix")


def test_exact_combination_is_recovered_from_its_plan(small_corpus, rng):
    plan = lincomb.build_plan(
        small_corpus, 60, model="materials", swaps=30, pool=5000, rng=rng, name="lc60"
    )
    assert plan.n_samples == 60 and plan.method == "lincomb"
    assert plan.grid.valid.ravel()[plan.bins].all()
    assert plan.meta["corpus"] == small_corpus.identity and plan.meta["n"] == 60
    assert np.isfinite(plan.meta["condition"])
    c_true = rng.uniform(0.0, 0.3, len(small_corpus))
    truth = _combination(small_corpus, c_true)
    est = reconstruct("lincomb", sample(truth, plan), plan=plan, corpus=small_corpus)
    np.testing.assert_allclose(est.meta["coefficients"], c_true, rtol=1e-8, atol=1e-10)
    assert metrics.relative_rms(est, truth) < 1e-6  # the float32 corpus product
    assert np.isnan(est.values[:, ~SMALL.reachable]).all()


def test_swaps_lower_the_plan_condition(small_corpus):
    opts = {"model": "materials", "sampling": "energy", "pool": 5000}
    none = lincomb.build_plan(small_corpus, 40, **opts, rng=np.random.default_rng(3))
    some = lincomb.build_plan(
        small_corpus, 40, **opts, swaps=60, screen=256, rng=np.random.default_rng(3)
    )
    assert some.meta["condition"] < none.meta["condition"]


def test_plan_round_trip_keeps_rows_and_weights(small_corpus, rng, tmp_path):
    plan = lincomb.build_plan(small_corpus, 30, pool=3000, rng=rng, name="lc30")
    back = plans.load(plan.save(tmp_path / "lc30.npz"))
    np.testing.assert_array_equal(lincomb.plan_rows(back), lincomb.plan_rows(plan))
    np.testing.assert_array_equal(back.data["weights"], plan.data["weights"])
    assert back.meta["corpus_names"] == list(small_corpus.names)


def test_noise_raises_error_gracefully_and_ridge_shrinks(small_corpus, rng):
    plan = lincomb.build_plan(small_corpus, 80, model="materials", pool=5000, rng=rng)
    truth = _combination(small_corpus, rng.uniform(0.0, 0.3, len(small_corpus)))
    errs = []
    for noise in (0.0, 0.01, 0.03):
        m = sample(truth, plan, noise=noise, rng=np.random.default_rng(1))
        est = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus)
        errs.append(metrics.relative_rms(est, truth))
    assert errs[0] < 1e-6 < errs[1] < errs[2] < 1.0
    m = sample(truth, plan, noise=0.03, rng=np.random.default_rng(1))
    plain = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus)
    shrunk = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus, ridge=1.0)
    assert np.linalg.norm(shrunk.meta["coefficients"]) < np.linalg.norm(plain.meta["coefficients"])


def test_without_a_plan_fits_every_measured_row(small_corpus, rng):
    truth = _combination(small_corpus, rng.uniform(0.0, 0.3, len(small_corpus)))
    est = lincomb.lincomb_method(truth, corpus=small_corpus, weighting="unit")
    assert metrics.relative_rms(est, truth) < 1e-6


def test_corpus_mismatch_and_bad_options_are_config_errors(small_corpus, rng):
    plan = lincomb.build_plan(small_corpus, 20, model="materials", pool=2000, rng=rng)
    truth = small_corpus.brdf(0)
    plan.meta["corpus_identity"] = "0" * 64
    with pytest.raises(ConfigError, match="made from corpus 000000000000"):
        lincomb.lincomb_method(sample(truth, plan), plan=plan, corpus=small_corpus)
    del plan.meta["corpus_identity"]  # a plan from before that key: the identity is "corpus"
    plan.meta["corpus"] = "1" * 64
    with pytest.raises(ConfigError, match="made from corpus 111111111111"):
        lincomb.lincomb_method(sample(truth, plan), plan=plan, corpus=small_corpus)
    with pytest.raises(ConfigError, match="needs a corpus"):
        lincomb.lincomb_method(truth, corpus=None)
    with pytest.raises(ConfigError, match="weighting"):
        lincomb.lincomb_method(truth, corpus=small_corpus, weighting="bogus")
    with pytest.raises(ConfigError, match="scaling"):
        lincomb.build_plan(small_corpus, 20, scaling="bogus", rng=rng)


def test_a_session_scanned_with_an_analyze_cwb_plan_reconstructs_with_lincomb(small_corpus, rng):
    # `brdflab analyze` keeps the corpus folder under "corpus" and the identity under
    # "corpus_identity"; the identity is what decides.
    bins = rng.choice(np.flatnonzero(SMALL.valid.ravel()), 400, replace=False)
    ident = {"corpus": str(small_corpus.path), "corpus_identity": small_corpus.identity}
    plan = plans.Plan(name="cwb", method="cwb", grid=SMALL, bins=np.sort(bins), meta=ident)
    truth = _combination(small_corpus, rng.uniform(0.0, 0.3, len(small_corpus)))
    est = reconstruct("lincomb", sample(truth, plan), plan=plan, corpus=small_corpus)
    assert metrics.relative_rms(est, truth) < 1e-3
    plan.meta["corpus_identity"] = "0" * 64
    with pytest.raises(ConfigError, match="made from corpus 000000000000…"):
        reconstruct("lincomb", sample(truth, plan), plan=plan, corpus=small_corpus)


# -- the tables model: each output channel a combination of all 3·M corpus tables ------------------


def _table_mix(corp, W: np.ndarray) -> TabulatedBrdf:
    flat = np.asarray(corp.values, dtype=np.float64).reshape(3 * len(corp), -1)
    values = (W @ flat).reshape(3, *corp.grid.shape)
    return TabulatedBrdf(np.where(corp.grid.valid, values, np.nan), name="tables-mix")


@pytest.fixture
def cross_channel_truth(small_corpus, rng):
    # Red from one material's blue table, green from two others' red and green, blue from a
    # fourth: a colour no corpus material has, so no shared-coefficient fit can reproduce it.
    W = np.zeros((3, 3 * len(small_corpus)))
    W[0, 3 * 2 + 2] = 0.8
    W[1, 3 * 5 + 0], W[1, 3 * 7 + 1] = 0.4, 0.5
    W[2, 3 * 9 + 1] = 0.3
    W += rng.uniform(0.0, 0.02, W.shape)
    return _table_mix(small_corpus, W)


def test_leverage_is_an_effective_dimension(small_corpus):
    lev, norms = lincomb.bin_leverage(small_corpus, ridge=1e-2)
    p = 3 * len(small_corpus)
    assert lev.shape == (SMALL.size,) and norms.shape == (p,)
    assert (lev[~SMALL.valid.ravel()] == 0).all() and (lev >= 0).all()
    assert 1.0 < lev.sum() < p  # ridge leverage sums to the effective number of coefficients
    assert lincomb.bin_leverage(small_corpus, ridge=1e-2)[0] is lev  # cached per process
    assert lincomb.bin_leverage(small_corpus, ridge=1e-1)[0].sum() < lev.sum()
    flat = np.asarray(small_corpus.values, dtype=np.float64).reshape(p, -1)
    np.testing.assert_allclose(norms, np.linalg.norm(flat, axis=1), rtol=1e-5)


def test_tables_model_reproduces_a_combination_of_corpus_tables(
    small_corpus, cross_channel_truth, rng
):
    truth = cross_channel_truth
    plan = lincomb.build_plan(small_corpus, 300, ridge=0.0, rng=rng, name="lc300")
    assert plan.meta["model"] == "tables" and plan.meta["sampling"] == "leverage"
    assert plan.n_samples == 300 and plan.grid.valid.ravel()[plan.bins].all()
    assert plan.data["weights"].shape == (300,)
    assert 0 < plan.meta["leverage_dof"] < 3 * len(small_corpus)
    est = reconstruct("lincomb", sample(truth, plan), plan=plan, corpus=small_corpus)
    assert est.meta["model"] == "tables"
    assert metrics.relative_rms(est, truth) < 1e-5  # exact up to the float32 corpus product
    assert np.isnan(est.values[:, ~SMALL.reachable]).all()
    # The paper's model, one coefficient per material shared by R, G, B, cannot: even fitted
    # to every row it misses the colour.
    dense = lincomb.lincomb_method(truth, corpus=small_corpus, model="materials")
    assert metrics.relative_rms(dense, truth) > 0.05


def test_tables_model_noise_degrades_gracefully_and_the_prior_shrinks(
    small_corpus, cross_channel_truth, rng
):
    truth = cross_channel_truth
    plan = lincomb.build_plan(small_corpus, 200, rng=rng)
    errs = []
    for noise in (0.0, 0.01, 0.03):
        m = sample(truth, plan, noise=noise, rng=np.random.default_rng(1))
        errs.append(
            metrics.relative_rms(lincomb.lincomb_method(m, plan=plan, corpus=small_corpus), truth)
        )
    # The prior (channels alike) biases this deliberately off-colour truth by ~1 %.
    assert errs[0] < 0.03 and errs[0] < errs[1] < errs[2] < 0.2
    m = sample(truth, plan, noise=0.03, rng=np.random.default_rng(1))
    loose = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus, ridge=1e-8)
    tight = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus, ridge=1e-1)
    norms = plan.data["table_norms"]
    assert np.linalg.norm(np.asarray(tight.meta["coefficients"]) * norms) < np.linalg.norm(
        np.asarray(loose.meta["coefficients"]) * norms
    )


def test_tables_plan_round_trip_picks_the_model_from_metadata(
    small_corpus, cross_channel_truth, rng, tmp_path
):
    truth = cross_channel_truth
    plan = lincomb.build_plan(small_corpus, 150, rng=rng, name="lc150")
    back = plans.load(plan.save(tmp_path / "lc150.npz"))
    assert back.method == "lincomb"
    keys = ("model", "sampling", "ridge", "channel_correlation", "mix", "leverage_ridge", "corpus")
    for key in (*keys, "draw", "prior", "prior_mix"):
        assert back.meta[key] == plan.meta[key]
    assert plan.meta["ridge"] == lincomb.LOO and plan.meta["draw"] == "systematic"
    np.testing.assert_array_equal(lincomb.plan_rows(back), lincomb.plan_rows(plan))
    for key in ("weights", "table_norms", "prior_factor"):
        np.testing.assert_array_equal(back.data[key], plan.data[key])
    measured = sample(truth, back)
    est = reconstruct("lincomb", measured, plan=back, corpus=small_corpus)
    ref = lincomb.lincomb_method(measured, plan=plan, corpus=small_corpus)
    assert est.meta["model"] == "tables" and est.meta["prior"] == "corpus"
    assert est.meta["ridge"] in tables_prior.RIDGE_GRID
    np.testing.assert_allclose(est.meta["coefficients"], ref.meta["coefficients"])
    # A tables plan of the second version (a fixed ridge, no prior factor): the i.i.d. prior.
    second = plans.Plan(
        "lc150",
        "lincomb",
        SMALL,
        back.bins,
        back.channels,
        data={k: v for k, v in back.data.items() if k != "prior_factor"},
        meta={**back.meta, "ridge": 1e-5},
    )
    old2 = reconstruct("lincomb", measured, plan=second, corpus=small_corpus)
    assert old2.meta["prior"] == "iid" and old2.meta["ridge"] == 1e-5
    # A plan from before the choice (no "model") is fitted with the paper's model.
    del back.meta["model"], back.meta["ridge"]
    old = reconstruct("lincomb", measured, plan=back, corpus=small_corpus)
    assert old.meta["model"] == "materials" and old.meta["ridge"] == 0.0
    assert np.asarray(old.meta["coefficients"]).shape == (len(small_corpus),)


def test_fit_tables_is_per_channel_and_leaves_unmeasured_channels_zero(rng):
    A = rng.lognormal(size=(120, 9))
    W_true = rng.uniform(size=(3, 9))
    channels = np.repeat([0, 1], 60)
    b = np.einsum("ij,ij->i", A, W_true[channels])
    W = lincomb.fit_tables(A, b, channels, np.linalg.norm(A, axis=0), ridge=0.0)
    np.testing.assert_allclose(W[:2], W_true[:2], rtol=1e-8)
    assert (W[2] == 0).all()


def test_tables_model_bad_options_are_config_errors(small_corpus, rng):
    with pytest.raises(ConfigError, match="unknown model"):
        lincomb.build_plan(small_corpus, 50, model="bogus", rng=rng)
    with pytest.raises(ConfigError, match="unknown sampling"):
        lincomb.build_plan(small_corpus, 50, sampling="bogus", rng=rng)
    with pytest.raises(ConfigError, match="materials model only"):
        lincomb.build_plan(small_corpus, 50, swaps=5, rng=rng)
    with pytest.raises(ConfigError, match="unknown draw"):
        lincomb.build_plan(small_corpus, 50, draw="bogus", rng=rng)
    with pytest.raises(ConfigError, match="unknown prior"):
        lincomb.build_plan(small_corpus, 50, prior="bogus", rng=rng)
    with pytest.raises(ConfigError, match="ridge must be a number"):
        lincomb.build_plan(small_corpus, 50, ridge="lots", rng=rng)
    with pytest.raises(ConfigError, match="tables model only"):
        lincomb.lincomb_method(small_corpus.brdf(0), corpus=small_corpus, ridge="loo")
    with pytest.raises(ConfigError, match="unknown model"):
        lincomb.lincomb_method(small_corpus.brdf(0), corpus=small_corpus, model="bogus")
    with pytest.raises(ConfigError, match="leverage ridge"):
        lincomb.bin_leverage(small_corpus, ridge=0.0)
    with pytest.raises(ConfigError, match="channel correlation"):
        lincomb.fit_tables(
            np.ones((3, 2)), np.ones(3), np.zeros(3), np.ones(2), channel_correlation=1
        )


def test_channel_correlation_lets_measured_channels_inform_an_unmeasured_one(small_corpus, rng):
    # Grey: the same combination of tables in every channel. Measure R and G only.
    W = np.tile(rng.uniform(0.0, 0.05, 3 * len(small_corpus)), (3, 1))
    truth = _table_mix(small_corpus, W)
    plan = lincomb.build_plan(small_corpus, 200, rng=rng)
    keep = plan.channels != 2
    rg = plans.Plan(
        "rg",
        "lincomb",
        SMALL,
        plan.bins[keep],
        plan.channels[keep],
        data={"weights": plan.data["weights"][keep], "table_norms": plan.data["table_norms"]},
        meta=plan.meta,
    )
    m = sample(truth, rg)
    errs = [
        metrics.relative_rms(
            lincomb.lincomb_method(m, plan=rg, corpus=small_corpus, channel_correlation=rho),
            truth,
            per_channel=True,
        )[2]
        for rho in (0.0, 0.999)
    ]
    assert errs[1] < 0.05 < 0.5 < errs[0]  # independent channels know nothing of blue


def test_analyze_writes_the_squared_tables_plan_that_evaluate_fits(small_corpus, tmp_path, capsys):
    out = tmp_path / "plans"
    args = ["analyze", "--corpus", str(small_corpus.path), "--out", str(out), "--json"]
    capsys.readouterr()
    assert main([*args, "--lincomb-n", "150"]) == 0
    summary = json.loads(capsys.readouterr().out)["lincomb"]
    assert summary["model"] == "tables-squared" and summary["samples"] == 150
    plan = plans.load(out / "lincomb-150.npz")
    assert plan.meta["model"] == "tables-squared" and plan.data["table_norms"].size == 72
    truth = tmp_path / "truth.binary"
    assert main(["synth", "ggx", "--grid", "16x16x32", "--out", str(truth)]) == 0
    capsys.readouterr()
    evaluate = ["evaluate", "--truth", str(truth), "--plan", str(out / "lincomb-150.npz")]
    code = main([*evaluate, "--method", "lincomb", "--corpus", str(small_corpus.path), "--json"])
    assert code == 0 and 0 <= json.loads(capsys.readouterr().out)["relative_rms"] < 1.0
    assert main([*args, "--lincomb-n", "120", "--lincomb-model", "materials"]) == 0
    assert plans.load(out / "lincomb-120.npz").meta["model"] == "materials"
    assert main([*args, "--lincomb-n", "90", "--lincomb-objective", "cosine"]) == 0
    plan = plans.load(out / "lincomb-90.npz")
    assert plan.meta["objective"] == "cosine" and plan.meta["model"] == "tables-squared"


def test_leave_one_out_ridge_is_near_the_best_fixed_one_and_adapts_to_noise(
    small_corpus, cross_channel_truth, rng
):
    truth = cross_channel_truth
    plan = lincomb.build_plan(small_corpus, 60, rng=rng)
    chosen, errs = [], []
    for noise in (0.0, 0.1):
        m = sample(truth, plan, noise=noise, rng=np.random.default_rng(2))
        est = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus)
        fixed = [
            metrics.relative_rms(
                lincomb.lincomb_method(m, plan=plan, corpus=small_corpus, ridge=r), truth
            )
            for r in tables_prior.RIDGE_GRID
        ]
        chosen.append(est.meta["ridge"])
        errs.append(metrics.relative_rms(est, truth))
        assert errs[-1] <= 1.1 * min(fixed) and errs[-1] < 0.5 * max(fixed)
    assert chosen[1] > chosen[0]  # noisier rows, more shrinkage


def test_learned_prior_and_systematic_draw_against_the_first_version(small_corpus, tmp_path):
    # Held out: synthetic material 12 (materials 0-11, the corpus, are the same recipes).
    truth = corpus.build("synthetic:13", tmp_path / "c13", grid=SMALL).brdf(12)
    errs = {}
    for label, opts in {
        "now": {},
        "first": {"draw": "random", "prior": "iid", "ridge": lincomb.TABLES_RIDGE},
    }.items():
        e = []
        for seed in range(6):
            plan = lincomb.build_plan(small_corpus, 60, rng=np.random.default_rng(seed), **opts)
            est = lincomb.lincomb_method(sample(truth, plan), plan=plan, corpus=small_corpus)
            e.append(metrics.relative_rms(est, truth))
        errs[label] = float(np.median(e))
    assert errs["now"] < errs["first"]


def test_squared_tables_model_reproduces_a_combination_with_squared_tables(small_corpus, rng):
    # Red from a table and a squared table: in the squared model's span, not the plain one's.
    flat = np.asarray(small_corpus.values, dtype=np.float64).reshape(3 * len(small_corpus), -1)
    atoms = np.concatenate([flat, flat**2])
    norms = np.linalg.norm(np.where(SMALL.valid.ravel(), atoms, 0.0), axis=1)
    # The squared table farthest from the plain tables' span.
    valid = atoms[:, SMALL.valid.ravel()]
    coef = np.linalg.lstsq(valid[:36].T, valid[36:].T, rcond=None)[0]
    miss = np.linalg.norm(valid[36:] - coef.T @ valid[:36], axis=1) / norms[36:]
    t = int(np.argmax(miss))
    assert miss[t] > 0.05
    W = np.zeros((3, atoms.shape[0]))
    W[:, 3 * 4 + 1] = 0.5
    W[0, 36 + t] = 0.5 * norms[3 * 4 + 1] / norms[36 + t]  # as bright as the other term
    values = (W @ atoms).reshape(3, *SMALL.shape)
    truth = TabulatedBrdf(np.where(SMALL.valid, values, np.nan), name="squared-mix")
    plan = lincomb.build_plan(small_corpus, 400, model="tables-squared", ridge=0.0, rng=rng)
    assert plan.data["table_norms"].shape == (72,) and plan.data["prior_factor"].shape == (72, 72)
    np.testing.assert_allclose(plan.data["table_norms"], norms, rtol=1e-6)
    est = reconstruct("lincomb", sample(truth, plan), plan=plan, corpus=small_corpus)
    assert est.meta["model"] == "tables-squared"
    assert np.asarray(est.meta["coefficients"]).shape == (3, 72)
    assert metrics.relative_rms(est, truth) < 1e-4  # exact up to the float32 corpus product
    plain = lincomb.build_plan(small_corpus, 400, ridge=0.0, rng=rng)
    est = reconstruct("lincomb", sample(truth, plain), plan=plain, corpus=small_corpus)
    assert metrics.relative_rms(est, truth) > 1e-3


@pytest.mark.parametrize("numba", ["1", "0"])
def test_squared_tables_combine_compiled_and_chunk_by_chunk(small_corpus, rng, monkeypatch, numba):
    monkeypatch.setenv("BRDFLAB_NUMBA", numba)
    assert (compiled.kernel("reconstruction._combine_kernel") is None) == (numba == "0")
    W = rng.normal(size=(3, 72))
    flat = np.asarray(small_corpus.values, dtype=np.float64).reshape(36, -1)
    want = (W @ np.concatenate([flat, flat**2])).reshape(3, *SMALL.shape)
    got = lincomb.combine_tables(small_corpus, W, chunk=1000)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4 * np.abs(want).max())


# -- the objective: which error a plan is made to minimise -------------------------------------


def test_cosine_objective_weighs_bins_by_cosines_and_never_draws_a_zero_weight_bin(
    small_corpus, rng
):
    c = metrics.objective_weights(SMALL, "cosine")
    np.testing.assert_allclose(c, np.where(SMALL.valid, metrics.cosine_weights(SMALL), 0.0).ravel())
    np.testing.assert_array_equal(metrics.objective_weights(SMALL, "relative"), SMALL.valid.ravel())
    gram, norms = tables_prior.table_gram(small_corpus, objective="cosine")
    flat = np.asarray(small_corpus.values, dtype=np.float64).reshape(3 * len(small_corpus), -1)
    np.testing.assert_allclose(gram, (flat * c) @ (flat * c).T, rtol=1e-9)
    plan = lincomb.build_plan(small_corpus, 200, objective="cosine", rng=rng)
    rel = lincomb.build_plan(small_corpus, 200, rng=np.random.default_rng(0))
    assert plan.meta["objective"] == "cosine" and rel.meta["objective"] == "relative"
    assert (c[plan.bins] > 0).all()
    np.testing.assert_allclose(plan.data["table_norms"], norms)
    # Each fit weight is the draw's 1/√(πN/n) times the bin's cosines: a sketch of the
    # cosine-weighted error.
    every, p = lincomb.leverage_probabilities(small_corpus, mix=0.9, objective="cosine")
    p = np.where(c[every % SMALL.size] > 0, p, 0.0)
    pi = inclusion_probabilities(p / p.sum(), 200)
    at = np.searchsorted(every, lincomb.plan_rows(plan))
    expected = c[every[at] % SMALL.size] / np.sqrt(pi[at] * every.size / 200)
    np.testing.assert_allclose(plan.data["weights"], expected, rtol=1e-12)
    with pytest.raises(ConfigError, match="unknown objective 'log'"):
        lincomb.build_plan(small_corpus, 20, objective="log", rng=rng)


def test_each_objective_plan_wins_in_its_own_metric(small_corpus, tmp_path):
    # Held out: synthetic material 12, boosted at grazing bins (cos θi·cos θo → 0) where no
    # corpus material rises, as MERL tables do: most of ‖f‖² sits where little light goes.
    base = corpus.build("synthetic:13", tmp_path / "c13", grid=SMALL).brdf(12)
    grazing = 1.0 + 5.0 * np.exp(-metrics.cosine_weights(SMALL) / 0.05)
    truth = TabulatedBrdf(base.values * grazing, name="grazing")
    errs = {}
    for objective in metrics.OBJECTIVES:
        e = []
        for seed in range(6):
            plan = lincomb.build_plan(
                small_corpus, 40, objective=objective, rng=np.random.default_rng(seed)
            )
            est = lincomb.lincomb_method(sample(truth, plan), plan=plan, corpus=small_corpus)
            e.append([metrics.relative_rms(est, truth), metrics.cosine_weighted_rms(est, truth)])
        errs[objective] = np.median(e, axis=0)
    assert errs["cosine"][1] < 0.5 * errs["relative"][1]  # measured 6.5 vs 22.8 %
    assert errs["relative"][0] < errs["cosine"][0]  # 33 vs 59 %


# -- the trend: the prior centred on the nearest corpus material ----------------------------------


def test_trend_recovers_a_scaled_corpus_material_and_old_plans_have_none(small_corpus, rng):
    truth = TabulatedBrdf(1.3 * small_corpus.brdf(7).values, name="scaled")
    plan = lincomb.build_plan(small_corpus, 30, rng=rng)
    assert plan.meta["trend"] == "material"
    est = lincomb.lincomb_method(sample(truth, plan), plan=plan, corpus=small_corpus)
    assert est.meta["trend"] == small_corpus.names[7]
    assert est.meta["trend_scale"] == pytest.approx(1.3, rel=1e-3)
    assert metrics.relative_rms(est, truth) < 1e-3
    old = plans.Plan(
        plan.name,
        plan.method,
        plan.grid,
        plan.bins,
        plan.channels,
        data=plan.data,
        meta={k: v for k, v in plan.meta.items() if k != "trend"},
    )
    est = lincomb.lincomb_method(sample(truth, old), plan=old, corpus=small_corpus)
    assert est.meta["trend"] is None and est.meta["trend_scale"] == 0.0
    with pytest.raises(ConfigError, match="unknown trend 'mean'"):
        lincomb.lincomb_method(sample(truth, plan), plan=plan, corpus=small_corpus, trend="mean")
    with pytest.raises(ConfigError, match="unknown trend 'mean'"):
        lincomb.build_plan(small_corpus, 30, trend="mean", rng=rng)


def test_trend_lowers_the_error_on_a_held_out_material_from_few_samples(small_corpus, tmp_path):
    truth = corpus.build("synthetic:13", tmp_path / "c13", grid=SMALL).brdf(12)
    errs = {}
    for trend in lincomb.TRENDS:
        e = []
        for seed in range(6):
            plan = lincomb.build_plan(small_corpus, 40, rng=np.random.default_rng(seed))
            m = sample(truth, plan)
            est = lincomb.lincomb_method(m, plan=plan, corpus=small_corpus, trend=trend)
            e.append(metrics.relative_rms(est, truth))
        errs[trend] = float(np.median(e))
    assert errs["material"] < 0.85 * errs["none"]  # measured 1.16 vs 1.56 %


def test_fit_tables_with_the_whitened_rows_given_is_the_same_fit(rng):
    A = rng.lognormal(size=(30, 12))
    b = A @ rng.uniform(0, 1, 12)
    o = rng.integers(0, 3, 30)
    norms = np.linalg.norm(A, axis=0)
    F = np.linalg.qr(rng.normal(size=(12, 12)))[0] * rng.uniform(0.5, 2, 12)
    plain = lincomb.fit_tables(A, b, o, norms, ridge=1e-3, prior=F)
    given = lincomb.fit_tables(A, b, o, norms, ridge=1e-3, prior=F, whitened=(A / norms) @ F)
    np.testing.assert_allclose(given, plain, rtol=1e-12)
    wrong = lincomb.fit_tables(A, b, o, norms, ridge=1e-3, prior=F, whitened=A / norms)
    assert not np.allclose(wrong, plain)  # it is used, not recomputed


def test_another_model_than_the_plans_fits_with_its_own_defaults(small_corpus, rng):
    # The plan's norms, prior and ridge belong to its model; asking for another one used to
    # mix them (a broadcast error, or "ridge 'loo' applies to the tables model only").
    truth = _combination(small_corpus, rng.uniform(0.0, 0.3, len(small_corpus)))
    squared = lincomb.build_plan(small_corpus, 200, model="tables-squared", rng=rng)
    tables = lincomb.build_plan(small_corpus, 200, model="tables", rng=rng)
    for plan, other in ((squared, "tables"), (tables, "tables-squared"), (tables, "materials")):
        est = reconstruct(
            "lincomb", sample(truth, plan), plan=plan, corpus=small_corpus, model=other
        )
        assert est.meta["model"] == other
        assert metrics.relative_rms(est, truth) < 0.05, (plan.meta["model"], other)


def test_plan_sizes_outside_what_the_grid_and_model_allow_are_config_errors(small_corpus, rng):
    rows = 3 * int(SMALL.valid.sum())
    with pytest.raises(ConfigError, match=f"1 to {rows:,} rows"):
        lincomb.build_plan(small_corpus, rows + 1, rng=rng)
    with pytest.raises(ConfigError, match="at least one row per corpus material"):
        lincomb.build_plan(small_corpus, len(small_corpus) - 1, model="materials", rng=rng)
    every = lincomb.build_plan(small_corpus, rows, rng=rng)  # the whole grid is a plan too
    assert every.n_samples == rows


def test_a_plan_for_a_rigs_reach_draws_there_and_fills_the_whole_table(small_corpus, rng):
    near = SMALL.valid & (np.arange(SMALL.n_td) < 12)[None, :, None]  # no grazing θd
    plan = lincomb.build_plan(small_corpus, 200, reach=near, rng=rng)
    assert near.ravel()[plan.bins].all() and plan.meta["reach_bins"] == int(near.sum())
    truth = _combination(small_corpus, rng.uniform(0.0, 0.3, len(small_corpus)))
    est = reconstruct("lincomb", sample(truth, plan), plan=plan, corpus=small_corpus)
    beyond = SMALL.valid & ~near
    assert np.all(np.isfinite(est.values[:, beyond]))  # extrapolated by the corpus
    assert metrics.relative_rms(est, truth) < 0.05
    with pytest.raises(ConfigError, match="only 3 rows lie in the rig's reach"):
        lincomb.build_plan(
            small_corpus,
            4,
            reach=np.eye(1, SMALL.size, 100, dtype=bool).reshape(SMALL.shape),
            rng=rng,
        )
    with pytest.raises(ConfigError, match="reach mask must be of shape"):
        lincomb.build_plan(small_corpus, 20, reach=np.ones(5, bool), rng=rng)


# Plans and fits as the code before the split into lincomb_rows / _fit / _plan made them (issue
# 13): the rows exactly, sums of the arrays and of the fitted coefficients to round-off.
PINNED = {
    "tables": (
        {},
        24,
        (
            "378 497 1003 1514 1525 2025 2527 3567 5637 7732 9156 9679 10224 11248 12953 14871 "
            "16865 16902 17406 17971 18444 18960 20464 23695"
        ),
        {"weights": 15.657241631398419, "table_norms": 1049985.04146082},
        (3.0232949749294997, 0.66194486464003),
    ),
    "tables-squared": (
        {"model": "tables-squared", "draw": "random", "pool": 400, "objective": "cosine"},
        30,
        (
            "338 485 514 625 1004 1475 1963 5277 8831 9101 9238 9699 9779 10157 10225 10226 "
            "10364 13323 13422 16523 16893 16921 16992 17352 17372 17384 17826 19187 19254 20227"
        ),
        {"weights": 12.704123399528859, "table_norms": 140631015.43227643},
        (64.56711808434918, 0.5209775080830483),
    ),
    "materials": (
        {"model": "materials", "swaps": 30, "scaling": "log", "pool": 300, "sampling": "energy"},
        16,
        "492 2431 2784 3058 4185 7437 9720 9907 10705 17310 17975 20486 20527 22165 23582 23623",
        {"weights": 20.68223666779269},
        (0.9407863331812729, None),
    ),
}


@pytest.mark.parametrize("case", PINNED)
def test_plans_and_fits_are_those_of_the_code_before_the_split(small_corpus, case):
    options, n, rows, sums, (coefficients, trend_scale) = PINNED[case]
    plan = lincomb.build_plan(small_corpus, n, rng=np.random.default_rng(7), **options)
    assert lincomb.plan_rows(plan).tolist() == [int(r) for r in rows.split()]
    for key, total in sums.items():
        np.testing.assert_allclose(np.sum(plan.data[key]), total, rtol=1e-9)
    truth = TabulatedBrdf(small_corpus.brdf(3).values ** 1.2, name="not in the corpus")
    est = lincomb.lincomb_method(sample(truth, plan), plan=plan, corpus=small_corpus)
    np.testing.assert_allclose(np.sum(np.abs(est.meta["coefficients"])), coefficients, rtol=1e-7)
    if trend_scale is not None:
        assert est.meta["trend"] == small_corpus.names[3]
        np.testing.assert_allclose(est.meta["trend_scale"], trend_scale, rtol=1e-7)
