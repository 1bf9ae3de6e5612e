"""Issue #5's acceptance run: a known material scanned on the simulated rig, reconstructed
with every method, scored against the error of ideal sampling of the same plans.

Shared by ``tests/app/test_acceptance.py`` and ``benchmarks/acceptance_table.py``; the
numbers and the reasoning are in ``docs/acceptance.md``.

Setup (all on an 8×8×16 grid, so that the 320×240 simulated camera reaches most bins):

- **Reachable bins**: the planner's coverage of every candidate arm angle gives each bin at
  least :data:`MIN_SAMPLES` samples, and the bin's upper θd edge lies inside the binning's
  grazing limit ``acos(min_cos)`` (above it only part of a bin is observable, and its
  measured mean is that part's, not the bin's).
- **Corpus**: :data:`CORPUS` synthetic materials on the grid. The CWB analysis sees them
  zeroed outside the reachable bins and its plan measures reachable bins only
  (``cwb_solve.build_plan(measurable=...)``); lincomb and PCA plans are drawn from the whole
  corpus and keep their reachable rows.
- **Scan**: one scan (``app.scan_runner.open_scan`` on ``--rig sim-small``: Modbus TCP turntable,
  Zaber stage with the white reference, the runner's rig calibration, DNGs, rawpy, EXR,
  bins) of the union of the plans; pull-push's plan is that union.
- **Truth**: the material's mean over each bin (the model at 4×4×4 sub-bin lower edges,
  averaged), which is what a bin of pixel samples estimates; NaN outside the reachable bins,
  so both errors are over the same bins.
- **Ideal**: what ``brdflab evaluate`` does — the truth at the plan's bins, reconstructed
  with the same method, plan and corpus, scored against the same truth.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.rig_link import RigLink
from app.scan_runner import open_scan
from core import metrics, plans
from core.acquisition.arm_angles import reach
from core.acquisition.bench import Bench
from core.acquisition.binning import BinningOptions, SphereGeometry, brdf_samples, trimmed_mean
from core.acquisition.hdr import binned_camera, read_exr
from core.acquisition.protocols import ScanDevices
from core.acquisition.scan import scan as core_scan
from core.acquisition.session import Session, measured_table
from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.grid import Grid
from core.materials import corpus as corpora
from core.materials.models.registry import parse_spec
from core.reconstruction import cwb_solve, lincomb, pca
from core.reconstruction.cwb import analyze
from core.reconstruction.reconstruct import reconstruct, sample
from core.tabulate import tabulate
from devices.clock import FakeClock
from devices.config import load_rig

GRID = Grid(8, 8, 16)
MATERIAL = "ggx(roughness=0.3,fresnel=gold)"
CORPUS = "synthetic:24"
MIN_SAMPLES = 2
METHODS = ("cwb", "lincomb", "pca", "pullpush")
#: measured_error ≤ FACTOR · max(ideal_error, FLOOR), relative RMS (docs/acceptance.md).
FACTOR = {"cwb": 9.0, "lincomb": 9.0, "pca": 2.0, "pullpush": 2.5}
FLOOR = 0.01
SUPERSAMPLE = 4


@dataclass
class Setup:
    reach: np.ndarray  # bool, GRID.shape
    corpus: corpora.Corpus
    plans: dict[str, plans.Plan]
    truth: TabulatedBrdf  # bin means, NaN outside reach
    ideal: dict[str, float]


def reachable(bench: Bench, *, options: BinningOptions | None = None) -> np.ndarray:
    """Bins the sim rig measures well (:func:`core.acquisition.arm_angles.reach`, ≥
    MIN_SAMPLES)."""
    return reach(bench, GRID, min_samples=MIN_SAMPLES, options=options)


def bin_mean_truth(spec: str, reach: np.ndarray) -> TabulatedBrdf:
    fine = Grid(*(SUPERSAMPLE * n for n in GRID.shape))
    values = tabulate(parse_spec(spec).eval, fine).values
    s = SUPERSAMPLE
    blocks = values.reshape(3, GRID.n_th, s, GRID.n_td, s, GRID.n_pd, s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # sub-bins all below the horizon
        mean = np.nanmean(blocks, axis=(2, 4, 6))
    mean = np.where(GRID.valid & reach, mean, np.nan)
    return TabulatedBrdf(mean, name=spec)


def _restricted(plan: plans.Plan, reach: np.ndarray) -> plans.Plan:
    keep = reach.ravel()[plan.bins]
    data = {k: (v[keep] if k == "weights" else v) for k, v in plan.data.items()}
    return plans.Plan(
        plan.name,
        plan.method,
        GRID,
        plan.bins[keep],
        plan.channels[keep],
        data=data,
        meta=plan.meta,
    )


def build(folder: Path, *, material: str = MATERIAL) -> Setup:
    """Corpus, plans, truth and the ideal-sampling errors (no scan yet)."""
    bench = load_rig("sim-small").geometry.bench()
    reach = reachable(bench)
    c = corpora.build(CORPUS, folder / "corpus", grid=GRID)
    zeroed = ((name, np.where(reach, c.values[i], 0.0)) for i, name in enumerate(c.names))
    cwb = analyze(zeroed, GRID, precision=0.03)
    the_plans = {
        "cwb": cwb_solve.build_plan(cwb, meta={"corpus": c.identity}, measurable=reach),
        "lincomb": _restricted(
            lincomb.build_plan(c, 400, rng=np.random.default_rng(0), name="lincomb-400"), reach
        ),
        "pca": _restricted(pca.build_plan(c, 100, rng=np.random.default_rng(1)), reach),
    }
    union = np.unique(np.concatenate([p.bins for p in the_plans.values()]))
    the_plans["pullpush"] = plans.Plan("acceptance", "union", GRID, union)
    truth = bin_mean_truth(material, reach)
    full = TabulatedBrdf(np.nan_to_num(truth.values, nan=0.0), name=truth.name)
    ideal = {m: error(m, sample(full, p), the_plans[m], c, truth) for m, p in the_plans.items()}
    return Setup(reach, c, the_plans, truth, ideal)


def error(method: str, measured: TabulatedBrdf, plan: plans.Plan, c, truth: TabulatedBrdf) -> float:
    """Relative RMS of ``method``'s reconstruction; inf when the method refuses the data."""
    try:
        estimate = reconstruct(method, measured, plan=plan, corpus=c)
    except ConfigError:
        return math.inf
    return float(metrics.compare(estimate, truth)["relative_rms"])


def scan(
    setup: Setup,
    folder: Path,
    *,
    material: str = MATERIAL,
    camera_settings: dict | None = None,
    exposures: str | None = None,
) -> Session:
    """Scan the union plan on the simulated rig (instant motion) into ``folder``.

    ``camera_settings`` change the sim camera's ``[camera]`` keys (e.g. a true arm zero that
    differs from the nominal one the session uses); ``exposures="auto"`` meters every angle.
    """
    clock = FakeClock()
    link = None
    rig: str | RigLink = "sim-small"
    if camera_settings:
        config = load_rig("sim-small").with_settings("camera", material=material, **camera_settings)
        link = RigLink("sim-small", config=config, clock=clock).connect()
        rig = link
    try:
        run = open_scan(
            rig,
            setup.plans["pullpush"],
            folder,
            material=material,
            clock=clock,
            min_samples=MIN_SAMPLES,
        )
        with run:
            events = run.events
            if exposures is not None:  # the runner's own generator, re-made with "auto"
                run.events.close()
                s = run.session
                events = core_scan(
                    run_devices(run),
                    s.bench,
                    s.plan,
                    s,
                    calibration=s.calibration,
                    exposures=exposures,
                )
                run.events = events
            for _ in events:
                pass
    finally:
        if link is not None:
            link.close()
    return Session.open(folder)


def run_devices(run) -> ScanDevices:
    link = run.link
    return ScanDevices(link.axes["turntable"], link.camera, link.axes.get("stage"))


def rebinned(session: Session, plan: plans.Plan, *, arm_offset_deg: float) -> TabulatedBrdf:
    """The session's HDR images binned again with the arm zero off by ``arm_offset_deg``."""
    b = session.bench
    geo = SphereGeometry(Bench(binned_camera(b.camera), b.sphere, b.arm), options=session.options)
    bins, values = [], []
    for entry in session.journal():
        radiance, _ = read_exr(session.folder / entry["hdr"])
        light = b.arm.light_position(float(entry["actual_deg"]) + arm_offset_deg)
        s = brdf_samples(
            radiance, geo, light, GRID, session.calibration, keep_bins=plan.bin_mask().ravel()
        )
        bins.append(s.bins)
        values.append(s.values)
    mean, _ = trimmed_mean(np.concatenate(bins), np.concatenate(values), n_bins=GRID.size)
    return TabulatedBrdf(np.where(GRID.valid, mean.reshape(3, *GRID.shape), np.nan))


def measured_errors(setup: Setup, measured: TabulatedBrdf) -> dict[str, float]:
    return {m: error(m, measured, setup.plans[m], setup.corpus, setup.truth) for m in METHODS}


def passes(method: str, measured_error: float, ideal_error: float) -> bool:
    return measured_error <= FACTOR[method] * max(ideal_error, FLOOR)


#: The honest measurement, then deliberately broken calibrations of it.
VARIANTS = ("as calibrated", "radiometric scale x2", "arm zero +5 deg", "arm zero +10 deg")


def variant(session: Session, setup: Setup, name: str) -> TabulatedBrdf:
    """The session's measured table under one of :data:`VARIANTS`."""
    if name == "as calibrated":
        return measured_table(session)
    if name == "radiometric scale x2":
        return TabulatedBrdf(measured_table(session).values * 2.0)
    offset = {"arm zero +5 deg": 5.0, "arm zero +10 deg": 10.0}[name]
    return rebinned(session, setup.plans["pullpush"], arm_offset_deg=offset)
