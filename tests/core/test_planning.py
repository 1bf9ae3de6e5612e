"""Photo plans (core.planning) and the footprint-fit reconstruction, on small grids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core import plans
from core.acquisition.pixel_view import bin_positions, peak_view
from core.brdf import TabulatedBrdf
from core.errors import ConfigError, FormatError
from core.grid import Grid
from core.materials import corpus as corpus_mod
from core.materials.models.registry import parse_spec
from core.metrics import cosine_weighted_rms
from core.planning import select
from core.planning.build import build_photo_plans, candidates, spread_rows
from core.planning.footprint import FOOTPRINT_FACTOR, footprint_theta_h, sphere_diameter_px
from core.planning.ideal import ideal, trimmed_noise
from core.planning.photo_plan import PhotoPlan, check_photo_counts, coverage, on_rig
from core.reconstruction import footprint_fit
from core.reconstruction.reconstruct import reconstruct
from core.tabulate import cell_means, field_at, tabulate
from devices.config import load_rig

from ..conftest import REPO

GRID = Grid(16, 16, 32)
N = 12
HELD_OUT = 5  # a material of synthetic:N left out of the corpus, then measured


@pytest.fixture(scope="module")
def sim():
    config = load_rig("sim-small")
    t = config.geometry.limits["turntable"]
    return config.geometry.bench(), (t.low, t.high)


@pytest.fixture(scope="module")
def corpora(tmp_path_factory):
    """(corpus without the held-out material, the held-out material's table)."""
    full = corpus_mod.build(f"synthetic:{N}", tmp_path_factory.mktemp("full"), grid=GRID)
    name = full.names[HELD_OUT]
    rest = corpus_mod.build(
        f"synthetic:{N}", tmp_path_factory.mktemp("rest"), grid=GRID, exclude=name
    )
    return rest, full.brdf(name)


@pytest.fixture(scope="module")
def photo_plans(corpora, sim):
    corpus, _ = corpora
    bench, limits = sim
    return build_photo_plans(
        corpus,
        bench,
        [1, 3],
        rig="sim-small",
        limits_deg=limits,
        step_deg=10.0,
        loo_materials=6,
        predict_materials=6,
        corpus_meta={"corpus_identity": corpus.identity},
    )


def test_a_lights_extent_widens_the_footprint_by_the_half_vectors_spread():
    point = load_rig("sim").geometry.bench()
    light = load_rig("sim-light").geometry.bench()  # 5 mm at 600 mm
    assert point.arm.half_vector_blur == 0.0
    assert math.degrees(light.arm.half_vector_blur) == pytest.approx(0.1194, abs=1e-3)
    assert footprint_theta_h(light) == pytest.approx(
        footprint_theta_h(point) + light.arm.half_vector_blur
    )
    # the lab camera's pixel at the mirror point integrates 3 θh bins with a point light, 5
    # with the 5 mm one; the fit's footprint (a whole pixel's span) takes 4 and 5
    assert footprint_fit.footprint_bins(Grid(), footprint_theta_h(point, factor=1)) == 3
    assert footprint_fit.footprint_bins(Grid(), footprint_theta_h(light, factor=1)) == 5
    assert footprint_fit.footprint_bins(Grid(), footprint_theta_h(point)) == 4
    assert footprint_fit.footprint_bins(Grid(), footprint_theta_h(light)) == 5


def test_the_sim_rigs_footprint_comes_from_its_geometry(sim):
    bench, _ = sim
    # 25.4 mm at 1 m with fx = 8000 raw, 4000 binned: ~101.6 px; 1/D rad ≈ 0.564°.
    assert sphere_diameter_px(bench) == pytest.approx(101.6, abs=0.2)
    theta = footprint_theta_h(bench, factor=1)
    assert math.degrees(theta) == pytest.approx(0.564, abs=0.005)
    assert footprint_theta_h(bench) == pytest.approx(FOOTPRINT_FACTOR * theta)
    assert footprint_fit.footprint_bins(Grid(), theta) == 8
    assert footprint_fit.footprint_bins(GRID, theta) == 2
    assert footprint_fit.footprint_bins(GRID, 0.0) == 0
    w = footprint_fit.footprint_solid_angle(Grid(), theta)
    assert np.all(w[:8] > 0) and np.all(w[8:] == 0)


def test_candidates_are_one_side_of_zero_within_the_limits():
    assert candidates((-170, 170), 10.0).tolist() == list(range(10, 171, 10))
    assert candidates((-170, 30), 10.0).tolist() == [-10 * k for k in range(1, 18)]
    with pytest.raises(ConfigError):
        candidates((0, 0), 1.0)


def test_a_photo_plan_round_trips_through_its_file(photo_plans, tmp_path):
    p = photo_plans[3]
    assert p.k == 3 and np.all(np.diff(p.angles_deg) > 0)
    path = p.to_plan().save(tmp_path / "photos-3.npz")
    back = plans.load(path)
    assert back.method == "footprint-fit" and back.meta["kind"] == "photos"
    assert back.meta["photos"] == 3 and back.meta["rig"] == "sim-small"
    q = PhotoPlan.from_plan(back)
    for name in ("angles_deg", "indptr", "bins", "counts", "footprint_theta_d"):
        assert np.array_equal(getattr(q, name), getattr(p, name)), name
    # The Plan's bins are the union of what the photos see: a bin-plan reader understands it.
    assert np.array_equal(back.bins, np.flatnonzero(p.total_counts() >= 1))
    assert set(back.meta["predicted"]) >= {
        "cosine_weighted_rms",
        "relative_rms",
        "relative_rms_below_grazing",
        "log_rmse",
    }
    assert back.meta["footprint_bins"] == 2 and back.meta["min_samples"] == 1
    # Greedy and exchange, or the angles spread evenly if the whole method prefers them.
    sel = back.meta["selection"]
    vs = sel["against_spread"]
    assert sel["how"] == ("spread" if vs["spread"] < vs["greedy+exchange"] else "greedy+exchange")
    assert len(sel["greedy_arm_angles_deg"]) == 3
    # A bin plan is not a photo plan; a photo plan missing its photos is a FormatError.
    with pytest.raises(FormatError):
        PhotoPlan.from_plan(plans.dense(GRID))
    broken = plans.load(path)
    del broken.data["photo_counts"]
    with pytest.raises(FormatError, match="photo_counts"):
        PhotoPlan.from_plan(broken)


def test_old_bin_plans_still_load(tmp_path):
    p = plans.Plan("old", "lincomb", GRID, np.array([3, 5, 7]), data={"rows": np.arange(3)})
    back = plans.load(p.save(tmp_path / "old.npz"))
    assert back.method == "lincomb" and back.bins.tolist() == [3, 5, 7]


def test_every_photo_sees_its_slice_and_its_mirror_point(sim):
    bench, _ = sim
    theta = footprint_theta_h(bench)
    cov = coverage(bench, GRID, [20.0, 90.0, 140.0], theta_fp=theta)
    _, i_td, _ = GRID.unravel(cov.valid)
    for k, alpha in enumerate([20.0, 90.0, 140.0]):
        row = cov.counts[k]
        td = i_td[row.indices]
        mid = alpha / 2 / 90 * GRID.n_td  # θd ≈ half the phase angle
        assert abs(np.average(td, weights=row.data) + 0.5 - mid) < 1.0
        assert cov.footprint_theta_d[k] == int(mid)
    # Nothing beyond the grazing limit (78.5°) counts as seen.
    assert i_td[cov.counts.indices].max() < 14


def test_ideal_puts_footprint_means_below_the_footprint(photo_plans, corpora):
    _, truth = corpora
    p = photo_plans[3]
    measured, counts = ideal(truth, p, noise=0.0)
    v = measured.values
    seen_field = cell_means(truth.values)
    n_fp = p.meta["footprint_bins"]
    for d in p.footprint_theta_d[p.footprint_theta_d >= 0]:
        block = v[:, :n_fp, d]
        ok = GRID.valid[:n_fp, d]
        # One value per channel over the group: the solid-angle mean, not the bin values.
        assert np.allclose(block[:, ok], block[:, ok][:, :1])
        w = footprint_fit.footprint_solid_angle(GRID, p.footprint_theta_h())[:n_fp]
        t = seen_field[:, :n_fp, d]
        ww = np.where(ok, w[:, None], 0.0)
        assert np.allclose(block[:, ok][:, 0], (t * ww).sum(axis=(1, 2)) / ww.sum())
    seen = counts.reshape(GRID.shape) > 0
    above = seen.copy()
    above[:n_fp] = False
    # Above it, what the pixels falling over each bin see: the bin's mean, not its lower edge.
    assert np.allclose(v[:, above], seen_field[:, above])
    assert not np.allclose(v[:, above], truth.values[:, above], rtol=1e-3)
    assert np.all(np.isnan(v[:, ~seen]))
    # Noise shrinks with the samples, ×1.1 from 4 on (the trim).
    assert trimmed_noise(0.02, np.array([1, 4, 100])) == pytest.approx([0.02, 0.011, 0.0022])


def test_the_ideal_error_falls_from_one_photo_to_three(photo_plans, corpora):
    corpus, truth = corpora
    err = {}
    for k, p in photo_plans.items():
        measured, counts = ideal(truth, p, noise=0.02, rng=np.random.default_rng(1))
        est = reconstruct("footprint-fit", measured, plan=p.to_plan(), corpus=corpus, counts=counts)
        assert np.all(np.isfinite(est.values[:, GRID.valid]))
        err[k] = cosine_weighted_rms(est, truth)
    assert err[3] < 0.7 * err[1], err
    pred = photo_plans[3].meta["predicted"]["cosine_weighted_rms"]
    assert pred["median"] < photo_plans[1].meta["predicted"]["cosine_weighted_rms"]["median"]


def test_the_footprint_equations_recover_a_sharp_peak(tmp_path_factory, sim):
    """A sharp held-out material: without the footprint means its sub-pixel peak is a guess."""
    grid = Grid(32, 32, 64)
    corpus = corpus_mod.build("synthetic:24", tmp_path_factory.mktemp("c32"), grid=grid)
    truth = tabulate(parse_spec("ggx(roughness=0.01,diffuse=0.1)").eval, grid, invalid=np.nan)
    bench, _ = sim
    theta = footprint_theta_h(bench)
    cov = coverage(bench, grid, [20.0, 50.0, 80.0, 110.0, 140.0], theta_fp=theta)
    p = PhotoPlan.from_coverage("photos-5", cov, range(5), meta={
        "footprint_theta_h_deg": math.degrees(theta),
    })  # fmt: skip
    measured, counts = ideal(truth, p, noise=0.0)
    errs = {}
    for w in (0.0, 1.0):
        est = reconstruct(
            "footprint-fit",
            measured,
            plan=p.to_plan(),
            corpus=corpus,
            counts=counts,
            footprint_weight=w,
        )
        errs[w] = cosine_weighted_rms(est, truth)
    assert errs[1.0] < 0.5 * errs[0.0], errs


def test_the_fit_never_explodes_and_never_refuses(corpora, rng):
    corpus, truth = corpora
    valid = GRID.valid
    top = float(np.max(corpus.values))
    # 99 % of the bins missing, noisy, some negative: finite, ≥ 0, bounded by the corpus.
    keep = rng.random(GRID.shape) < 0.01
    noisy = truth.values * (1 + 0.3 * rng.standard_normal(truth.values.shape)) - 0.01
    m = TabulatedBrdf(np.where(keep & valid, noisy, np.nan))
    est = reconstruct("footprint-fit", m, corpus=corpus, footprint_theta_h_deg=0.6)
    assert np.all(np.isfinite(est.values[:, valid])) and np.all(est.values[:, valid] >= 0)
    assert np.max(est.values[:, valid]) < 10 * top
    # Nothing measured at all: the corpus mean.
    empty = TabulatedBrdf(np.full((3, *GRID.shape), np.nan))
    est = reconstruct("footprint-fit", empty, corpus=corpus)
    mean = np.asarray(corpus.values, dtype=np.float64).mean(axis=0)
    assert np.allclose(est.values[:, valid], mean[:, valid], rtol=1e-4, atol=1e-9)
    # One channel only, a single bin, huge counts: still a whole table.
    one = np.full((3, GRID.size), np.nan)
    one[1, np.flatnonzero(valid.ravel())[100]] = 0.3
    est = reconstruct(
        "footprint-fit",
        TabulatedBrdf(one.reshape(3, *GRID.shape)),
        corpus=corpus,
        counts=np.full(GRID.shape, 1e9),
    )
    assert np.all(np.isfinite(est.values[:, valid]))
    with pytest.raises(ConfigError, match="counts"):
        reconstruct("footprint-fit", empty, corpus=corpus, counts=np.ones(7))
    with pytest.raises(ConfigError, match="corpus"):
        reconstruct("footprint-fit", empty)


def test_a_plan_taken_on_another_rig_gets_that_rigs_footprint(photo_plans, sim, tmp_path):
    bench, limits = sim
    p = photo_plans[3]
    assert on_rig(p, bench, rig="sim-small", limits_deg=limits) is p
    rig = tmp_path / "lab.toml"
    text = (REPO / "resources" / "rigs" / "sim-small.toml").read_text()
    text = text.replace("fx = 8000.0", "fx = 32000.0").replace("fy = 8000.0", "fy = 32000.0")
    text = text.replace("width = 320", "width = 1280").replace("height = 240", "height = 960")
    text = text.replace("cx = 159.5", "cx = 639.5").replace("cy = 119.5", "cy = 479.5")
    rig.write_text(text)
    lab = load_rig(str(rig))
    t = lab.geometry.limits["turntable"]
    q = on_rig(p, lab.geometry.bench(), rig="lab", limits_deg=(t.low, t.high))
    assert q is not p and np.array_equal(q.angles_deg, p.angles_deg)
    assert q.meta["footprint_theta_h_deg"] == pytest.approx(p.meta["footprint_theta_h_deg"] / 4)
    assert q.total_counts().sum() > 10 * p.total_counts().sum()
    assert q.meta["planned_on"]["rig"] == "sim-small"


def test_photo_counts_are_checked():
    assert check_photo_counts("20,3,3") == [3, 20]
    for bad in ("0", "-2", "a", "3,,4", ""):
        with pytest.raises(ConfigError, match="--photos"):
            check_photo_counts(bad)


def test_the_score_is_the_leave_one_out_fit(corpora, sim):
    """The Gram-matrix score equals the error of fitting a corpus material from the others."""
    corpus, _ = corpora
    bench, _ = sim
    theta = footprint_theta_h(bench)
    cov = coverage(bench, GRID, [40.0, 100.0], theta_fp=theta)
    opts = footprint_fit.Options(footprint_theta_h=theta, window_deg=0.0)
    layout = footprint_fit.Layout(GRID, theta)
    scorer = select.Scorer(corpus, cov, layout, np.array([2]), opts)
    score = scorer.errors(scorer.union([0, 1])[1])[0]
    # The same by building the table: material 2 measured ideally, fitted from the rest.
    p = PhotoPlan.from_coverage(
        "p", cov, [0, 1], meta={"footprint_theta_h_deg": math.degrees(theta)}
    )
    truth = corpus.brdf(2)
    measured, counts = ideal(truth, p, noise=0.0)
    others = [n for i, n in enumerate(corpus.names) if i != 2]

    class Subset:
        grid = corpus.grid
        values = np.asarray(corpus.values)[[corpus.index(n) for n in others]]
        identity = "subset"

    est = footprint_fit.fit(measured, Subset(), counts=counts, options=opts)
    # The fit weighs a bin n/(n + 0.05), the score 1: the same to within that.
    assert cosine_weighted_rms(est, truth) == pytest.approx(score, rel=0.02)
    # A repeated photo adds nothing to the score's rows.
    seen, _, fps = scorer.union([0])
    assert np.allclose(scorer.added(seen, fps, 0), 0.0)


def test_the_fit_models_what_the_pixels_see_of_each_bin(corpora, photo_plans):
    """A corpus material seen as its bins' means is recovered at its bins' lower edges."""
    corpus, _ = corpora
    member = corpus.brdf(corpus.names[2])
    p = photo_plans[3]
    seen = p.total_counts().reshape(GRID.shape) > 0
    seen[: p.meta["footprint_bins"]] = False
    means = cell_means(member.values)
    measured = TabulatedBrdf(np.where(seen, means, np.nan), name="m")
    counts = np.where(seen, 50, 0)
    plan = p.to_plan()
    errors = {}
    for rows in (True, False):
        opts = footprint_fit.Options(footprint_weight=0.0, cell_mean_rows=rows)
        est = footprint_fit.fit(measured, corpus, counts=counts, plan=plan, options=opts)
        errors[rows] = cosine_weighted_rms(est, member)
    assert errors[True] < 1e-3  # in the corpus's span, modelled as measured: exact
    assert errors[False] > 10 * errors[True]  # fitted as if the means were lower-edge values


def test_spread_rows_lie_evenly_over_the_candidates():
    angles = np.arange(5.0, 156.0, 1.0)
    rows = spread_rows(angles, 4)
    assert angles[rows].tolist() == [5.0, 55.0, 105.0, 155.0]
    assert len(set(spread_rows(angles[:3], 3))) == 3  # as many as candidates: each once


def test_bin_positions_say_where_in_its_bin_a_bins_pixels_lie(sim, corpora, photo_plans):
    bench, _ = sim
    p = photo_plans[3]
    pos = bin_positions(bench, GRID, p.angles_deg)
    seen = p.total_counts().reshape(GRID.shape) > 0
    assert np.all(np.isfinite(pos[:, seen]))  # every bin a photo sees has its pixels' mean
    finite = np.isfinite(pos)
    assert np.all((pos[finite] >= 0) & (pos[finite] < 1))
    # A photo's θd spans a few bins: its pixels do not lie evenly over them.
    assert np.nanstd(pos[1]) > 0.05
    # A corpus member seen at those positions is recovered, where cell-mean rows are off.
    corpus, _ = corpora
    member = corpus.brdf(corpus.names[2])
    seen[: p.meta["footprint_bins"]] = False
    measured = TabulatedBrdf(np.where(seen, field_at(member.values, pos), np.nan), name="m")
    opts = footprint_fit.Options(footprint_weight=0.0)
    errors = [
        cosine_weighted_rms(
            footprint_fit.fit(
                measured, corpus, counts=np.where(seen, 50, 0), options=opts, positions=at
            ),
            member,
        )
        for at in (pos, None)
    ]
    assert errors[0] < 1e-3 < errors[1]


def test_the_ideal_near_the_peak_is_what_the_pixels_there_see(sim, corpora, photo_plans):
    bench, _ = sim
    _, truth = corpora
    p = photo_plans[3]
    view = peak_view(bench, GRID, p.angles_deg, cfa="RGGB", samples=2, max_theta_h_deg=6.0)
    assert view.theta_h_bins == 5 and view.bins.size > 0
    measured, counts = ideal(truth, p, noise=0.0, peak=view)
    flat = measured.values.reshape(3, -1)
    for c in range(3):
        assert np.allclose(flat[c, view.bins], view.apply(truth.values.reshape(3, -1)[c], c))
    assert np.array_equal(counts[view.bins], view.pixels)
    # Near the peak nothing else is measured; above it the plan's bins are, as without a view.
    near = np.arange(GRID.size) < view.theta_h_bins * GRID.n_td * GRID.n_pd
    others = near & ~np.isin(np.arange(GRID.size), view.bins)
    assert np.all(np.isnan(flat[:, others])) and np.all(counts[others] == 0)
    _, plain_counts = ideal(truth, p, noise=0.0)
    assert np.array_equal(counts[~near], plain_counts[~near])
    # The fit takes the view and still recovers a corpus member seen through it exactly.
    corpus, _ = corpora
    member = corpus.brdf(corpus.names[2])
    seen_member, n = ideal(member, p, noise=0.0, peak=view)
    est = footprint_fit.fit(seen_member, corpus, counts=n, plan=p.to_plan(), peak=view)
    assert cosine_weighted_rms(est, member) < 0.02


def test_the_prediction_is_the_fit_of_what_the_pixels_see(sim, corpora, photo_plans):
    """The leave-one-out prediction (Grams) is the error of the fit (tables), the peak's own
    fits and the pixels' view of the peak included."""
    corpus, _ = corpora
    bench, _ = sim
    p = photo_plans[3]
    theta = float(p.meta["footprint_theta_h_deg"])
    cov = coverage(bench, GRID, p.angles_deg, theta_fp=math.radians(theta))
    rows = range(len(p.angles_deg))
    view = peak_view(bench, GRID, p.angles_deg, samples=2, max_theta_h_deg=6.0)
    truth = corpus.brdf(2)
    others = [n for i, n in enumerate(corpus.names) if i != 2]

    class Subset:
        grid = corpus.grid
        values = np.asarray(corpus.values)[[corpus.index(n) for n in others]]
        identity = "subset"

    seen = PhotoPlan.from_coverage("p", cov, rows, meta={"footprint_theta_h_deg": theta})
    measured, counts = ideal(truth, seen, noise=0.0, peak=view)
    errors = {}
    for peak_theta_h in (0.0, 6.0):
        opts = footprint_fit.Options(
            footprint_theta_h=math.radians(theta),
            peak_window_deg=4.0,
            peak_theta_h_deg=peak_theta_h,
        )
        layout = footprint_fit.Layout.of(GRID, opts)
        assert (layout.n_peak > layout.n_fp) == (peak_theta_h > 0)
        predicted = select.predict(
            corpus, cov, rows, layout, opts, materials=np.array([2]), grazing_deg=78.5, peak=view
        )["per_material"][corpus.names[2]]["cosine_weighted_rms"]
        est = footprint_fit.fit(measured, Subset(), counts=counts, options=opts, peak=view)
        errors[peak_theta_h] = cosine_weighted_rms(est, truth)
        assert errors[peak_theta_h] == pytest.approx(predicted, rel=0.03)
    assert errors[0.0] != pytest.approx(errors[6.0], rel=1e-3)  # the peak's own fits differ


def test_the_peak_correction_makes_the_view_of_the_peak_what_the_pixels_measured(
    sim, corpora, photo_plans
):
    corpus, _ = corpora
    bench, _ = sim
    p = photo_plans[3]
    view = peak_view(bench, GRID, p.angles_deg, samples=2, max_theta_h_deg=6.0)
    layout = footprint_fit.Layout(GRID, 0.0, math.radians(6.0))
    est = corpus.brdf(3).values[1].reshape(-1).astype(np.float64)
    n = view.pixels.astype(np.float64)
    seen = view.apply(est, 1)
    # What the pixels saw of the estimate: nothing to correct.
    same = footprint_fit.correct_peak(est, seen, n, view, 1, layout)
    assert np.allclose(same, est, rtol=1e-6, equal_nan=True)
    # A peak 20 % higher than the estimate's: the view of the corrected peak moves most of
    # the way there, and only the peak's bins change.
    th = np.repeat(np.arange(GRID.n_th), GRID.n_td * GRID.n_pd)
    truth = np.where(th < layout.n_peak, 1.2 * est, est)
    measured = view.apply(truth, 1)
    fixed = footprint_fit.correct_peak(est, measured, n, view, 1, layout)
    ok = np.isfinite(measured)
    before = np.abs(seen[ok] / measured[ok] - 1)
    after = np.abs(view.apply(fixed, 1)[ok] / measured[ok] - 1)
    assert np.median(after) < 0.5 * np.median(before)
    far = th >= layout.n_peak
    assert np.array_equal(fixed[far], est[far], equal_nan=True)
    peak = (th < layout.n_peak) & np.isfinite(est) & (est > 0)
    assert np.all(fixed[peak] >= est[peak] * (1 - 1e-9))  # raised, never lowered


def test_the_peak_fit_between_the_photos_theta_d_is_interpolated_not_copied():
    """Two θd the photos saw, one table fitting each: a slice in the gap between them takes a
    blend weighted by its distance, a slice beyond them the outermost fit."""
    n_td, q = 30, 2
    td_deg = 3.0 * np.arange(n_td)  # 0, 3, …, 87°
    grams = np.zeros((n_td, q, q))
    rhs = np.zeros((n_td, q))
    for t, a in ((2, [1.0, 0.0]), (20, [0.0, 1.0])):
        grams[t] = 100 * np.eye(q)
        rhs[t] = 100 * np.array(a)
    none = np.zeros_like(grams), np.zeros_like(rhs)
    prior = np.full(q, 0.5)

    def peak(gap_windows: float) -> np.ndarray:
        opts = footprint_fit.Options(peak_window_deg=2.0, gap_windows=gap_windows, local_ridge=1e-8)
        _, _, a_peak = footprint_fit.solve(
            grams, rhs, *none, td_deg, prior, opts, peak_grams=grams, peak_rhs=rhs
        )
        assert a_peak is not None
        return a_peak

    a = peak(1.0)
    assert a[2] == pytest.approx([1, 0], abs=1e-4)  # measured slices keep their own fits
    assert a[20] == pytest.approx([0, 1], abs=1e-4)
    for t in (5, 11, 17):  # θd 15, 33, 51°: linear between 6° and 60°
        w = (td_deg[t] - 6.0) / 54.0
        assert a[t] == pytest.approx([1 - w, w], abs=1e-4)
    assert a[27] == pytest.approx([0, 1], abs=1e-4)  # beyond the last: held
    # Off, the window copies the nearer side's fit into the gap.
    off = peak(0.0)
    assert off[5] == pytest.approx([1, 0], abs=1e-3)
    assert off[17] == pytest.approx([0, 1], abs=1e-3)
    with pytest.raises(ConfigError, match="gap_windows"):
        footprint_fit.Options(gap_windows=-1.0)


def test_beyond_the_photos_the_local_fit_is_the_edges_window_not_its_last_slice():
    """One photo's θd: many rows in two slices, a few in the edge slice that ask for another
    table. Far beyond, the fit is held at what the window at the edge fitted, not taken from
    the edge slice's few rows alone (from one photo that made 1,285 % of dark-red-paint)."""
    n_td, q = 30, 2
    td_deg = 3.0 * np.arange(n_td)
    grams = np.zeros((n_td, q, q))
    rhs = np.zeros((n_td, q))
    for t, w, a in ((10, 100.0, [1.0, 0.0]), (11, 100.0, [1.0, 0.0]), (12, 1.0, [0.0, 1.0])):
        grams[t] = w * np.eye(q)
        rhs[t] = w * np.array(a)
    none = np.zeros_like(grams), np.zeros_like(rhs)

    def local(gap_windows: float) -> np.ndarray:
        opts = footprint_fit.Options(window_deg=4.0, gap_windows=gap_windows, local_ridge=1e-8)
        _, a_local, _ = footprint_fit.solve(grams, rhs, *none, td_deg, np.full(q, 0.5), opts)
        assert a_local is not None
        return a_local

    a = local(1.0)
    assert a[13, 0] > 0.9  # the window at the edge: mostly the well-measured table
    for t in (14, 20, 29):
        assert a[t] == pytest.approx(a[13], abs=1e-9)
    for t in (0, 5):
        assert a[t] == pytest.approx(a[9], abs=1e-9)
    assert local(0.0)[25] == pytest.approx([0, 1], abs=1e-3)  # the edge slice's rows alone
