"""The linear-combination method: a new BRDF as a combination of corpus BRDFs (Matusik et al.
2003, section 7), and the public names of its parts.

``lincomb_method`` (registered as ``"lincomb"``) fits the measured rows of a scan with the model a
plan names and returns the whole table. The parts live beside it: rows, their scores and their
draw in ``core.reconstruction.lincomb_rows``; the models and their fits in
``core.reconstruction.lincomb_fit``; plans in ``core.reconstruction.lincomb_plan``
(:func:`build_plan`); the tables models' learned prior in ``core.reconstruction.tables_prior``.
Their public names are importable from here too. How the defaults were chosen, with the errors
measured: ``docs/study-lincomb-pca.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core.brdf import TabulatedBrdf
from core.errors import ConfigError, check_choice
from core.plans import Plan, corpus_folder
from core.reconstruction.lincomb_fit import (
    CHANNEL_CORRELATION,
    LOO,
    MODELS,
    TABLE_MODELS,
    TABLES_RIDGE,
    TRENDS,
    check_ridge,
    combine,
    combine_tables,
    fit,
    fit_tables,
    fit_tables_model,
)
from core.reconstruction.lincomb_plan import (
    PRIORS,
    SWAP_POOL,
    build_plan,
    check_plan_size,
    materials_plan,
    tables_plan,
)
from core.reconstruction.lincomb_rows import (
    LEVERAGE_RIDGE,
    SAMPLINGS,
    SCALINGS,
    SwapProgress,
    bin_leverage,
    condition,
    corpus_rows,
    draw_rows,
    leverage_probabilities,
    plan_rows,
    row_energy,
    row_probabilities,
    rows_to_plan_arrays,
    scale_rows,
    select_rows,
    table_rows,
    valid_rows,
)
from core.reconstruction.reconstruct import method

__all__ = [
    "CHANNEL_CORRELATION",
    "LEVERAGE_RIDGE",
    "LOO",
    "MAX_FIT_ROWS",
    "MODELS",
    "PRIORS",
    "SAMPLINGS",
    "SCALINGS",
    "SWAP_POOL",
    "TABLES_RIDGE",
    "TABLE_MODELS",
    "TRENDS",
    "WEIGHTINGS",
    "SwapProgress",
    "bin_leverage",
    "build_plan",
    "check_corpus",
    "check_plan_size",
    "check_ridge",
    "combine",
    "combine_tables",
    "condition",
    "corpus_rows",
    "draw_rows",
    "fit",
    "fit_tables",
    "fit_tables_model",
    "leverage_probabilities",
    "lincomb_method",
    "materials_plan",
    "plan_rows",
    "row_energy",
    "row_probabilities",
    "rows_to_plan_arrays",
    "scale_rows",
    "select_rows",
    "table_rows",
    "tables_plan",
    "valid_rows",
]

#: Row weightings of the fit: ``plan`` (the plan's ``data["weights"]``, else none), ``none``
#: (the paper's pseudo-inverse on raw values), ``unit`` (1/‖row‖ across the corpus).
WEIGHTINGS = ("plan", "none", "unit")
#: Most rows a plan-less fit gathers from a measured table (drawn at random beyond that).
MAX_FIT_ROWS = 200_000


def _measured_rows(
    measured: TabulatedBrdf, plan: Plan | None, rng: np.random.Generator | None
) -> np.ndarray:
    """Rows to fit: every channel measured at the plan's bins, else every finite valid row
    (capped). A scan measures R, G and B wherever it measures: the channels the plan did not
    draw come free, and fitting them lowered the error (docs/study-lincomb-pca.md)."""
    flat = measured.values.reshape(-1)
    if plan is not None:
        if plan.grid != measured.grid:
            raise ConfigError(f"plan {plan.name} is on {plan.grid}, the scan on {measured.grid}")
        size = plan.grid.size
        bins = np.unique(plan_rows(plan) % size)
        rows = (np.arange(3)[:, None] * size + bins[None, :]).ravel()  # sorted: channel-major
        return rows[np.isfinite(flat[rows])]
    rows = valid_rows(measured.grid)
    rows = rows[np.isfinite(flat[rows])]
    if rows.size > MAX_FIT_ROWS:
        rng = rng or np.random.default_rng(0)
        rows = np.sort(rng.choice(rows, size=MAX_FIT_ROWS, replace=False))
    return rows


def _row_weights(
    rows: np.ndarray, X: np.ndarray, plan: Plan | None, weighting: str
) -> np.ndarray | None:
    """Per-equation weights (len(rows),) for the fit, or None for an unweighted one."""
    if weighting == "unit":
        norms = np.linalg.norm(X, axis=1)
        return 1.0 / np.where(norms > 0, norms, 1.0)
    if weighting == "plan" and plan is not None and "weights" in plan.data:
        drawn = plan_rows(plan)
        w = np.asarray(plan.data["weights"], dtype=np.float64)
        # A channel the plan did not draw takes the mean weight of its bin's drawn rows.
        size = plan.grid.size
        bins, where = np.unique(drawn % size, return_inverse=True)
        per_bin = np.bincount(where, weights=w) / np.bincount(where)
        out = per_bin[np.searchsorted(bins, rows % size)]
        at = np.minimum(np.searchsorted(drawn, rows), drawn.size - 1)
        own = drawn[at] == rows
        out[own] = w[at[own]]
        return out
    return None


def check_corpus(corpus: Any, plan: Plan | None, grid: Any) -> None:
    """Raise ConfigError if there is no corpus, or it is not the plan's or on ``grid``."""
    if corpus is None:
        folder = corpus_folder(plan)
        made = f" (the plan was made from {folder})" if folder else ""
        raise ConfigError(f"this method needs a corpus{made} (brdflab corpus build makes one)")
    if corpus.grid != grid:
        raise ConfigError(f"the corpus is on a {corpus.grid} grid, the measurement on {grid}")
    if plan is None:
        return
    # Lincomb and PCA plans keep the identity under "corpus"; `brdflab analyze`'s CWB plans keep
    # the folder there and the identity under "corpus_identity".
    made_from = plan.meta.get("corpus_identity", plan.meta.get("corpus"))
    if made_from not in (None, corpus.identity):
        raise ConfigError(
            f"plan {plan.name} was made from corpus {str(made_from)[:12]}…, "
            f"not from {corpus.path} ({corpus.identity[:12]}…)"
        )


@method("lincomb")
def lincomb_method(
    measured: TabulatedBrdf,
    *,
    plan: Plan | None = None,
    corpus: Any = None,
    model: str | None = None,
    ridge: float | str | None = None,
    channel_correlation: float | None = None,
    trend: str | None = None,
    weighting: str = "plan",
    rng: np.random.Generator | None = None,
    **_: Any,
) -> TabulatedBrdf:
    """Fit the measured rows with a linear model of the corpus and return it everywhere.

    Parameters
    ----------
    measured : TabulatedBrdf
        Values at measured (bin, channel) rows, NaN elsewhere.
    plan : Plan, keyword-only
        Every channel measured (finite) at its bins is fitted: its own rows, and the channels
        a scan measured beside them (weighted like their bin's drawn rows). Without a plan,
        every finite valid row is (at most :data:`MAX_FIT_ROWS`, drawn with ``rng``).
    corpus : Corpus, keyword-only
        Required; must be the plan's corpus.
    model : {"materials", "tables", "tables-squared"} or None, keyword-only
        None: the plan's ``meta["model"]``; ``"materials"`` for plans made before there was a
        choice and for plan-less fits.
    ridge : float, "loo" or None, keyword-only
        Relative ridge; None: the plan's ``meta["ridge"]``, else :data:`TABLES_RIDGE` for the tables
        model and 0 (the paper's pseudo-inverse) for the materials model (see
        ``core.reconstruction.lincomb_fit``). ``"loo"`` (tables model) chooses it from
        ``core.reconstruction.tables_prior.RIDGE_GRID`` by leave-one-out on the measured rows; with
        more rows than unknowns it falls back to :data:`TABLES_RIDGE`.
    channel_correlation : float or None, keyword-only
        Tables model: prior correlation of the channels' coefficients; None: the plan's
        ``meta["channel_correlation"]``, else :data:`CHANNEL_CORRELATION`.
    trend : {"material", "none"} or None, keyword-only
        Tables models: ``material`` centres the prior on the corpus material that, scaled, best
        explains the rows (``core.reconstruction.tables_prior.nearest_material``), and fits the
        rest; ``none`` centres it on 0. None: the plan's ``meta["trend"]``, else ``none`` (plans
        made before there was a choice). With more rows than unknowns there is no trend.
    weighting : {"plan", "none", "unit"}, keyword-only
        ``plan`` multiplies each equation by the plan's weight for its row (1/√p of the
        draw, :func:`build_plan`; none without a plan or weights); ``none`` fits raw values,
        as the paper; ``unit`` divides each equation by its corpus row norm.
    rng : numpy Generator, keyword-only

    Returns
    -------
    TabulatedBrdf
        Full table (3, n_th, n_td, n_pd) in 1/sr; ``meta`` holds the model, the coefficients
        (materials: (M,); tables: (3, 3·M)), the rows fitted and the ridge used (and for
        the tables model the prior, ``"corpus"`` when the plan stores one, else ``"iid"``,
        and the ``trend`` material's name and ``trend_scale``, or None and 0).
    """
    check_corpus(corpus, plan, measured.grid)
    check_choice("weighting", weighting, WEIGHTINGS)
    plan_model = plan.meta.get("model", "materials") if plan is not None else None
    model = model or plan_model or "materials"
    check_choice("model", model, MODELS)
    # The plan's fit options, norms and prior belong to its own model; another model asked
    # for gets its defaults (its draw weights still apply: they are the rows').
    same_model = plan is not None and model == plan_model
    pm = plan.meta if same_model else {}
    if ridge is None:
        ridge = pm.get("ridge", TABLES_RIDGE if model in TABLE_MODELS else 0.0)
    ridge = check_ridge(ridge)
    if ridge == LOO and model not in TABLE_MODELS:
        raise ConfigError(f"ridge {LOO!r} applies to the tables model only")
    rows = _measured_rows(measured, plan, rng)
    if rows.size < 1:
        raise ConfigError("nothing measured to fit")
    b = measured.values.reshape(-1)[rows]
    size = measured.grid.size
    if model in TABLE_MODELS:
        X = table_rows(corpus, rows % size, squares=model == "tables-squared")
    else:
        X = corpus_rows(corpus, rows)
    scale = _row_weights(rows, X, plan, weighting)
    if scale is not None:
        X, b = X * scale[:, None], b * scale
    meta: dict[str, Any] = {"model": model, "rows": int(rows.size)}
    if model in TABLE_MODELS:
        pdata = plan.data if same_model else {}
        values = _fit_tables(
            corpus, X, b, rows // size, meta, pm, pdata, ridge, channel_correlation, trend
        )
    else:
        c = fit(X, b, ridge=ridge)
        meta["ridge"] = ridge
        meta["coefficients"] = c.tolist()
        values = combine(corpus, c)
    return TabulatedBrdf(values, name=measured.name, meta=meta)


def _fit_tables(
    corpus: Any,
    X: np.ndarray,
    b: np.ndarray,
    channels: np.ndarray,
    meta: dict[str, Any],
    plan_meta: dict[str, Any],
    plan_data: dict[str, Any],
    ridge: float | str,
    channel_correlation: float | None,
    trend: str | None,
) -> np.ndarray:
    """:func:`lincomb_method`'s tables-model half: the plan's norms, prior and defaults, the fit
    (``core.reconstruction.lincomb_fit.fit_tables_model``) and its ``meta``; returns the table."""
    if "table_norms" in plan_data:
        norms = np.asarray(plan_data["table_norms"], dtype=np.float64)
    else:  # the tables' norms over the fitted rows stand in for the whole table's
        norms = np.linalg.norm(X, axis=0)
        norms = np.where(norms > 0, norms, 1.0)
    if channel_correlation is None:
        channel_correlation = float(plan_meta.get("channel_correlation", CHANNEL_CORRELATION))
    F = plan_data.get("prior_factor")
    trend = trend or plan_meta.get("trend", "none")
    check_choice("trend", trend, TRENDS)
    W, ridge, m, s = fit_tables_model(
        X,
        b,
        channels,
        norms,
        n_materials=len(corpus),
        ridge=ridge,
        channel_correlation=channel_correlation,
        prior=F,
        trend=trend,
    )
    meta.update(channel_correlation=channel_correlation, ridge=ridge)
    meta.update(trend=corpus.names[m] if m >= 0 else None, trend_scale=s)
    meta["prior"] = "iid" if F is None else "corpus"
    meta["coefficients"] = W.tolist()
    return combine_tables(corpus, W)
