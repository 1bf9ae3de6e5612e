"""``photos-K`` plans for a rig and a corpus: candidates, coverage, selection, prediction.

:func:`build_photo_plans` is what ``brdflab analyze --rig R --photos 3,20`` runs:

1. the candidate arm angles: every ``step_deg`` within the turntable's limits, on one side of
   zero (an isotropic BRDF's photo at −α is the mirror image of the one at α), those whose
   photo sees anything;
2. what each candidate's photo sees (:func:`core.planning.photo_plan.coverage`, the scan's own
   pixel mapping and masks) and where its mirror point lies;
3. one greedy order up to the largest K, each K its prefix, then an exchange pass per K
   (:mod:`core.planning.select`), scored by the leave-one-out error of the reconstruction;
4. the predicted error of each plan, every corpus material fitted from the others.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np

from core.acquisition import arm_angles
from core.acquisition.bench import Bench
from core.acquisition.binning import BinningOptions
from core.acquisition.pixel_view import PeakView, peak_view
from core.errors import ConfigError
from core.planning import select
from core.planning.footprint import FOOTPRINT_FACTOR, footprint_theta_h, sphere_diameter_px
from core.planning.photo_plan import Coverage, PhotoPlan, coverage, rig_identity
from core.reconstruction.footprint_fit import NAME as METHOD
from core.reconstruction.footprint_fit import Layout, Options
from core.reconstruction.footprint_fit import footprint_bins as n_footprint_bins

#: Spacing of the candidate arm angles, degrees.
STEP_DEG = 1.0
#: The reconstruction settings a plan chooses among (``peak_window_deg``,
#: ``footprint_weight``), by the leave-one-out error of the whole method. Below the footprint
#: the global fit, or local fits in θd of growing width: the wider window also carries the
#: peak's rise beyond the last photo's θd into the grazing strip, where metals hold most of
#: their cosine-weighted energy at θh ≈ 0 (``docs/photo-plans.md``). A footprint weight of 0.3
#: beat 1 at every K measured, so the choice is over the window alone.
FIT_CHOICES = ((0.0, 0.3), (2.0, 0.3), (4.0, 0.3), (8.0, 0.3))
#: Materials the choice among :data:`FIT_CHOICES` is scored on.
CHOICE_MATERIALS = 12


def candidates(limits_deg: tuple[float, float], step_deg: float) -> np.ndarray:
    """Arm angles on the wider side of zero, every ``step_deg`` from ``step_deg`` to the limit."""
    low, high = float(limits_deg[0]), float(limits_deg[1])
    if not step_deg > 0:
        raise ConfigError(f"the candidate step must be positive, got {step_deg}")
    if high >= -low and high > 0:
        return arm_angles.candidate_angles(max(low, step_deg), high, step_deg=step_deg)
    if low < 0:
        return -arm_angles.candidate_angles(max(-high, step_deg), -low, step_deg=step_deg)
    raise ConfigError(f"turntable limits {limits_deg} leave no arm angle away from zero")


def build_photo_plans(
    corpus,
    bench: Bench,
    ks: Sequence[int],
    *,
    rig: str,
    limits_deg: tuple[float, float],
    step_deg: float = STEP_DEG,
    binning: BinningOptions | None = None,
    cfa: str | None = None,
    fit: Options | None = None,
    footprint_factor: float = FOOTPRINT_FACTOR,
    loo_materials: int | None = select.LOO_MATERIALS,
    exchange_passes: int = 1,
    exchange_window_deg: float = select.EXCHANGE_WINDOW_DEG,
    predict_materials: int | None = None,
    min_samples: int = 1,
    choose_fit: bool = True,
    compare_spread: bool = True,
    corpus_meta: dict | None = None,
    progress: select.Progress | None = None,
    log=None,
) -> dict[int, PhotoPlan]:
    """One photo plan per K in ``ks`` (see the module notes).

    Parameters
    ----------
    corpus : Corpus
    bench : Bench
        The rig's (nominal) geometry.
    ks : sequence of int
        Numbers of photos.
    rig : str, keyword-only
        The rig's name (recorded).
    limits_deg : (float, float), keyword-only
        The turntable's soft limits.
    step_deg : float, keyword-only
        Candidate spacing.
    binning : BinningOptions, keyword-only
        Must match the scan's (its grazing limit, the light's housing).
    cfa : str, keyword-only
        The camera's Bayer pattern (:data:`core.acquisition.pixel_view.BAYER`): the rows near
        the peak are what its pixels see there (:func:`core.acquisition.pixel_view.peak_view`)
        in every prediction, as in the reconstruction of a session; None: each channel sees
        the whole binned pixel.
    fit : Options, keyword-only
        The reconstruction's settings; the footprint is the rig's.
    footprint_factor : float, keyword-only
        The footprint is this many times 1/D (see :mod:`core.planning.footprint`).
    loo_materials : int or None, keyword-only
        Materials each selection score leaves out in turn (None or 0: all).
    exchange_passes, exchange_window_deg : keyword-only
        The exchange pass (0 passes: greedy only).
    predict_materials : int or None, keyword-only
        Materials the predicted error is averaged over (None: all).
    min_samples : int, keyword-only
        Least samples for a bin to count as seen (1: every bin a pixel falls in).
    choose_fit : bool, keyword-only
        Choose the reconstruction's ``peak_window_deg`` and ``footprint_weight`` among
        :data:`FIT_CHOICES` by the leave-one-out error of the largest plan (else ``fit``'s).
    compare_spread : bool, keyword-only
        Hold each K's greedy choice against K arm angles spread evenly over the candidates
        (:func:`against_spread`) and keep the better.
    corpus_meta : dict, keyword-only
        Recorded as is (folder, identity).
    progress : callable(done, total, what), keyword-only
    log : callable(str), keyword-only
        One line per stage.
    """
    ks = sorted({int(k) for k in ks})
    if not ks or ks[0] < 1:
        raise ConfigError("a photo plan needs at least 1 photo")
    if len(corpus) < 2:
        raise ConfigError("photo plans need a corpus of at least 2 materials (leave-one-out)")
    if min_samples < 1:
        raise ConfigError(f"min_samples must be at least 1, not {min_samples}")
    say = log or (lambda _line: None)
    binning = binning or BinningOptions()
    grid = corpus.grid
    theta_fp = footprint_theta_h(bench, factor=footprint_factor)
    base = fit or Options()
    options = dataclasses.replace(base, footprint_theta_h=theta_fp)
    started = time.monotonic()
    cands = candidates(limits_deg, step_deg)
    cov = coverage(
        bench,
        grid,
        cands,
        theta_fp=theta_fp,
        options=binning,
        progress=(lambda d, t: progress(d, t, "coverage")) if progress else None,
    )
    if min_samples > 1:
        c = cov.counts.tocsr(copy=True)
        c.data[c.data < min_samples] = 0
        c.eliminate_zeros()
        cov = Coverage(grid, cov.angles_deg, c, cov.footprint_theta_d)
    seeing = np.flatnonzero(np.diff(cov.counts.tocsr().indptr) > 0)
    if not seeing.size:
        raise ConfigError(f"rig {rig}: no arm angle within {limits_deg} sees the sphere lit")
    cov = cov.take(seeing)
    if ks[-1] > len(cov):
        raise ConfigError(
            f"--photos {ks[-1]}: rig {rig} has only {len(cov)} candidate arm angles "
            f"{step_deg:g}° apart within its limits"
        )
    layout = Layout.of(grid, options)
    say(
        f"rig {rig}: sphere {sphere_diameter_px(bench):.0f} binned px across, footprint "
        f"θh < {math.degrees(theta_fp):.3f}° ({layout.n_fp} θh bins of {grid.n_th}); "
        f"{len(cov)} candidate arm angles every {step_deg:g}° "
        f"({time.monotonic() - started:.1f} s)"
    )
    t = time.monotonic()
    loo = select.pick_materials(len(corpus), loo_materials)
    tables = select.Tables(corpus, layout, cell_mean_rows=options.cell_mean_rows)
    scorer = select.Scorer(corpus, cov, layout, loo, options, tables=tables)
    say(f"tables of {len(corpus)} materials ({time.monotonic() - t:.1f} s)")
    t = time.monotonic()
    order, greedy_scores = select.greedy(scorer, ks[-1], progress=progress)
    say(
        f"greedy order of {len(order)} photos ({time.monotonic() - t:.1f} s): "
        + ", ".join(f"{cov.angles_deg[r]:g}°" for r in order)
    )
    grazing = math.degrees(math.acos(binning.min_cos))
    ident = rig_identity(bench, limits_deg, binning)
    views: dict[tuple[int, ...], PeakView] = {}

    def view_of(rows: Sequence[int]) -> PeakView:
        """What the pixels near the peak see from these candidates' photos (kept)."""
        key = tuple(sorted(int(r) for r in rows))
        if key not in views:
            angles = [float(cov.angles_deg[r]) for r in key]
            views[key] = peak_view(bench, grid, angles, options=binning, cfa=cfa)
        return views[key]

    plans: dict[int, PhotoPlan] = {}
    for k in ks:
        t = time.monotonic()
        rows, score = order[:k], greedy_scores[k - 1]
        how = "greedy"
        if exchange_passes > 0:
            rows, score = select.exchange(
                scorer,
                rows,
                cov.angles_deg,
                window_deg=exchange_window_deg,
                passes=exchange_passes,
                progress=progress,
            )
            how = "greedy+exchange"
        greedy_rows = rows
        rows, how, spread = against_spread(
            corpus,
            cov,
            rows,
            how,
            layout,
            options,
            grazing,
            say,
            tables,
            view_of,
            compare=compare_spread,
        )
        if how == "spread":  # the selection's score of what was kept
            score = scorer.score(rows)
        chosen, chosen_by = options, None
        if choose_fit:
            chosen, chosen_by = choose(
                corpus, cov, rows, layout, options, grazing, say, tables, view_of
            )
        predicted = select.predict(
            corpus,
            cov,
            rows,
            layout,
            chosen,
            materials=select.pick_materials(len(corpus), predict_materials),
            grazing_deg=grazing,
            tables=tables,
            progress=progress,
            peak=view_of(rows),
        )
        meta = {
            "rig": rig,
            "rig_identity": ident,
            "turntable_limits_deg": [float(limits_deg[0]), float(limits_deg[1])],
            "min_cos": binning.min_cos,
            "grazing_deg": round(grazing, 3),
            **(corpus_meta or {}),
            "sphere_px": round(sphere_diameter_px(bench), 2),
            "footprint_theta_h_deg": math.degrees(theta_fp),
            "footprint_bins": n_footprint_bins(grid, theta_fp),
            "footprint_factor": footprint_factor,
            "min_samples": int(min_samples),
            "fit": {**chosen.fit_meta(), "chosen_by": chosen_by},
            "selection": {
                "how": how,
                "score": "mean leave-one-out cosine-weighted RMS of the global fit",
                "score_value": score,
                "greedy_score": greedy_scores[k - 1],
                "candidates": len(cov),
                "step_deg": step_deg,
                "loo_materials": int(loo.size),
                "exchange_window_deg": exchange_window_deg if exchange_passes > 0 else None,
                "greedy_arm_angles_deg": [float(cov.angles_deg[r]) for r in greedy_rows],
                "against_spread": spread,
            },
            "predicted": predicted,
        }
        plan = PhotoPlan.from_coverage(f"photos-{k}", cov, rows, meta=meta)
        plan.method = METHOD
        plans[k] = plan
        cw = predicted["cosine_weighted_rms"]
        say(
            f"photos-{k}: {how} ({time.monotonic() - t:.1f} s), arm angles "
            + ", ".join(f"{a:g}°" for a in plan.angles_deg)
            + f"; predicted cos-weighted RMS median {100 * cw['median']:.2f} % "
            f"(mean {100 * cw['mean']:.2f} %) over {predicted['materials']} materials"
        )
    return plans


def spread_rows(angles_deg: np.ndarray, k: int) -> list[int]:
    """``k`` candidate rows whose arm angles lie evenly from the first candidate to the last."""
    targets = np.linspace(angles_deg.min(), angles_deg.max(), k) if k > 1 else [angles_deg.mean()]
    rows: list[int] = []
    for t in targets:
        order = np.argsort(np.abs(angles_deg - t), kind="stable")
        rows.append(int(next(r for r in order if r not in rows)))
    return rows


def against_spread(
    corpus, cov, rows, how, layout, options, grazing, say, tables, view_of, *, compare=True
):
    """The greedy rows or K angles spread evenly (θd ≈ half the angle: evenly in θd), whichever
    the whole method's leave-one-out error over :data:`CHOICE_MATERIALS` materials prefers.

    The selection's score is the global fit's, which the local fits in θd do not share: it
    gathers photos where the global fit gains most (pairs a degree apart, the grazing end),
    where the local fits want every θd near a photo. Measured on the paper's four materials from
    20 ideal photos on ``--rig sim``, spreading took the cosine-weighted median from 9.8 to
    7.4 % (``docs/photo-plans.md``).
    """
    if not compare or len(rows) < 3:
        return rows, how, None
    t = time.monotonic()
    mats = select.pick_materials(len(corpus), CHOICE_MATERIALS)
    spread = spread_rows(cov.angles_deg, len(rows))
    errs = []
    for r in (rows, spread):
        p = select.predict(
            corpus,
            cov,
            r,
            layout,
            options,
            materials=mats,
            grazing_deg=grazing,
            tables=tables,
            peak=view_of(r),
        )
        errs.append(p["cosine_weighted_rms"]["mean"])
    kept, kept_how = (spread, "spread") if errs[1] < errs[0] else (rows, how)
    say(
        f"  {len(rows)} photos: {how} {100 * errs[0]:.2f} %, spread evenly {100 * errs[1]:.2f} % "
        f"(mean leave-one-out over {mats.size} materials, {time.monotonic() - t:.1f} s): "
        f"{kept_how} kept"
    )
    return kept, kept_how, {"materials": int(mats.size), how: errs[0], "spread": errs[1]}


def choose(corpus, cov, rows, layout, options, grazing, say, tables, view_of):
    """The settings of :data:`FIT_CHOICES` with the least mean leave-one-out error for ``rows``."""
    t = time.monotonic()
    mats = select.pick_materials(len(corpus), CHOICE_MATERIALS)
    trials = []
    for peak, weight in FIT_CHOICES:
        o = dataclasses.replace(options, peak_window_deg=peak, footprint_weight=weight)
        p = select.predict(
            corpus,
            cov,
            rows,
            layout,
            o,
            materials=mats,
            grazing_deg=grazing,
            tables=tables,
            peak=view_of(rows),
        )
        trials.append((p["cosine_weighted_rms"]["mean"], peak, weight))
    best = min(trials)
    say(
        f"  fit settings for {len(rows)} photos by leave-one-out over {mats.size} materials "
        f"({time.monotonic() - t:.1f} s): "
        + ", ".join(f"peak {pk:g}°/footprint {w:g}: {100 * e:.2f} %" for e, pk, w in trials)
    )
    chosen = dataclasses.replace(options, peak_window_deg=best[1], footprint_weight=best[2])
    by = {
        "materials": int(mats.size),
        "mean_cosine_weighted_rms": {
            f"peak_window {pk:g}, footprint_weight {w:g}": e for e, pk, w in trials
        },
    }
    return chosen, by
