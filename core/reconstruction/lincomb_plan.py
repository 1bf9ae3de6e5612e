"""Plans of the linear combination: which (bin, channel) rows to measure, for each model.

:func:`build_plan` is the one entry point: it checks the options, draws the rows
(``core.reconstruction.lincomb_rows.draw_rows``) and hands them to the model's builder,
:func:`tables_plan` (the tables models: the table norms and the learned prior go into the plan) or
:func:`materials_plan` (the paper's model: optionally greedy swaps, :func:`select_rows`). The plan
records the model and the fit's options, which ``core.reconstruction.lincomb.lincomb_method``
follows. Measurements that chose the defaults: ``docs/study-lincomb-pca.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core.errors import ConfigError, check_choice
from core.metrics import OBJECTIVES
from core.plans import Plan
from core.reconstruction.lincomb_fit import (
    CHANNEL_CORRELATION,
    LOO,
    MODELS,
    TABLE_MODELS,
    TRENDS,
    check_ridge,
)
from core.reconstruction.lincomb_rows import (
    LEVERAGE_RIDGE,
    SAMPLINGS,
    SCALINGS,
    SwapProgress,
    _unit_rows,
    bin_leverage,
    condition,
    corpus_rows,
    draw_rows,
    rows_to_plan_arrays,
    scale_rows,
    select_rows,
)
from core.reconstruction.sampling import DRAWS
from core.reconstruction.tables_prior import PRIOR_MIX, prior_factor, table_gram

#: Priors of the tables models' coefficients: learned from the corpus
#: (``core.reconstruction.tables_prior``), or i.i.d. (the first version).
PRIORS = ("corpus", "iid")
#: Candidate pool drawn before greedy swaps (``swaps > 0``).
SWAP_POOL = 200_000


def check_plan_size(corpus: Any, n: int, *, model: str, prior: str = "corpus") -> None:
    """Raise ConfigError unless a plan of ``n`` rows of ``model`` can be drawn from ``corpus``:
    1 to 3 × the grid's valid bins, at least one row per material for the materials model, and
    two materials or more for a learned prior (each is fitted from the others)."""
    rows_there = 3 * int(np.count_nonzero(corpus.grid.valid))
    if not 0 < n <= rows_there:
        raise ConfigError(
            f"a lincomb plan needs 1 to {rows_there:,} rows (3 channels × the grid's valid "
            f"bins), not {n:,}"
        )
    if model == "materials" and n < len(corpus):
        raise ConfigError(
            f"the materials model needs at least one row per corpus material ({len(corpus)}), "
            f"not {n}"
        )
    if model in TABLE_MODELS and prior == "corpus" and len(corpus) < 2:
        raise ConfigError(
            "the learned prior fits each corpus material from the others: it needs 2 materials "
            f"or more, this corpus has {len(corpus)}"
        )


def build_plan(
    corpus: Any,
    n: int = 800,
    *,
    model: str = "tables",
    objective: str = "relative",
    sampling: str = "leverage",
    scaling: str = "unit",
    mix: float | None = None,
    leverage_ridge: float = LEVERAGE_RIDGE,
    draw: str = "systematic",
    prior: str = "corpus",
    prior_mix: float = PRIOR_MIX,
    trend: str = "material",
    ridge: float | str | None = None,
    channel_correlation: float = CHANNEL_CORRELATION,
    swaps: int = 0,
    candidates: int = 64,
    screen: int = 1024,
    pool: int | None = None,
    reach: np.ndarray | None = None,
    rng: np.random.Generator,
    progress: SwapProgress | None = None,
    name: str = "lincomb-800",
) -> Plan:
    """A plan of ``n`` (bin, channel) constraints for the linear-combination method.

    ``n`` counts scalar measurements (paper: 800; at least ``len(corpus)`` for the materials
    model); ``model`` (:data:`MODELS`) is recorded in the plan and fitted by the reconstruction,
    by default with ``ridge`` (a relative ridge, or ``"loo"``: chosen per fit by leave-one-out;
    None: ``"loo"`` for the tables models, 0 otherwise). The rows are drawn (``objective``,
    ``sampling``, ``mix``, ``leverage_ridge``, ``draw``, ``pool``, ``reach``:
    ``core.reconstruction.lincomb_rows.draw_rows``; ``mix`` None: 0.9 for ``leverage``, 0.5 for
    ``energy``; ``pool`` None: ``n``, or :data:`SWAP_POOL` with swaps) and handed to the model's
    builder: :func:`tables_plan` (``prior``, ``prior_mix``, ``trend``, ``channel_correlation``)
    or :func:`materials_plan` (``scaling``, ``swaps``, ``candidates``, ``screen``, ``progress``).

    Returns
    -------
    Plan
        method ``"lincomb"``, one channel per row, ``data["weights"]`` (n,) the fit weight of
        each row in plan order (sorted rows ``channel · size + bin``); ``meta`` the corpus
        identity and names, n, model, the draw's options, ``ridge`` and ``reach_bins``; the
        builder adds its own arrays and keys.

    Raises
    ------
    ConfigError
        An unknown option; swaps with a tables model; more rows than the grid holds, or fewer
        than the materials model's unknowns.
    """
    check_choice("model", model, MODELS)
    check_choice("draw", draw, DRAWS)
    check_choice("prior", prior, PRIORS)
    check_choice("sampling", sampling, SAMPLINGS)
    check_choice("scaling", scaling, SCALINGS)
    check_choice("objective", objective, OBJECTIVES)
    check_choice("trend", trend, TRENDS)
    if model in TABLE_MODELS and swaps:
        raise ConfigError("swaps apply to the materials model only")
    check_plan_size(corpus, n, model=model, prior=prior)
    mix = (0.9 if sampling == "leverage" else 0.5) if mix is None else mix
    pool = SWAP_POOL if pool is None and swaps else pool
    drawn = {"objective": objective, "sampling": sampling, "mix": mix, "draw": draw}
    rows, weights = draw_rows(
        corpus, n, **drawn, leverage_ridge=leverage_ridge, pool=pool, reach=reach, rng=rng
    )
    meta = _plan_meta(corpus, n, model, drawn, ridge, reach, leverage_ridge)
    if model in TABLE_MODELS:
        return tables_plan(
            corpus,
            n,
            rows,
            weights,
            meta,
            squares=model == "tables-squared",
            objective=objective,
            leverage_ridge=leverage_ridge,
            prior=prior,
            prior_mix=prior_mix,
            trend=trend,
            channel_correlation=channel_correlation,
            rng=rng,
            name=name,
        )
    return materials_plan(
        corpus,
        n,
        rows,
        weights,
        meta,
        scaling=scaling,
        swaps=swaps,
        candidates=candidates,
        screen=screen,
        rng=rng,
        progress=progress,
        name=name,
    )


def _plan_meta(
    corpus: Any,
    n: int,
    model: str,
    drawn: dict[str, Any],
    ridge: float | str | None,
    reach: np.ndarray | None,
    leverage_ridge: float,
) -> dict[str, Any]:
    """The meta every lincomb plan starts with: the corpus, n, the model, the draw's options
    (``drawn``: objective, sampling, mix, draw), the fit's ``ridge`` (checked; None: ``"loo"``
    for the tables models, 0 for the materials model), the bins in ``reach`` and, for a leverage
    draw, its ridge."""
    if ridge is None:
        ridge = LOO if model in TABLE_MODELS else 0.0
    meta: dict[str, Any] = {
        "corpus": corpus.identity,
        "corpus_identity": corpus.identity,  # the key CWB plans keep it under too
        "corpus_names": list(corpus.names),
        "n": int(n),
        "model": model,
        "objective": drawn["objective"],
        "sampling": drawn["sampling"],
        "mix": float(drawn["mix"]),
        "draw": drawn["draw"],
        "ridge": check_ridge(ridge),
    }
    if reach is not None:
        reach = np.asarray(reach, dtype=bool)
        meta["reach_bins"] = int(np.count_nonzero(reach & corpus.grid.valid))
    if drawn["sampling"] == "leverage":
        meta["leverage_ridge"] = float(leverage_ridge)
    return meta


def tables_plan(
    corpus: Any,
    n: int,
    rows: np.ndarray,
    weights: np.ndarray,
    meta: dict[str, Any],
    *,
    squares: bool = False,
    objective: str = "relative",
    leverage_ridge: float = LEVERAGE_RIDGE,
    prior: str = "corpus",
    prior_mix: float = PRIOR_MIX,
    trend: str = "material",
    channel_correlation: float = CHANNEL_CORRELATION,
    rng: np.random.Generator,
    name: str,
) -> Plan:
    """The tables models' plan from drawn rows (:func:`build_plan`'s half for them).

    Keeps ``n`` of the rows (at random if more were drawn) and stores what the fit needs
    beside them, computed in the ``objective``'s weighting.

    Parameters
    ----------
    corpus : Corpus
    n : int
    rows, weights : ndarray, shape (k,)
        Sorted rows and their fit weights (``core.reconstruction.lincomb_rows.draw_rows``).
    meta : dict
        :func:`build_plan`'s meta; extended in place.
    squares : bool, keyword-only
        The ``tables-squared`` model: the atoms are the tables and their squares.
    objective : {"relative", "cosine"}, keyword-only
        The plan's objective (``core.reconstruction.lincomb_rows.draw_rows``).
    leverage_ridge : float, keyword-only
        λ of the leverage scores whose sum is recorded (``leverage_dof``).
    prior : {"corpus", "iid"}, keyword-only
        The coefficients' prior, learned from the corpus
        (``core.reconstruction.tables_prior.prior_factor``, stored in ``data["prior_factor"]``)
        or i.i.d.
    prior_mix : float, keyword-only
        Weight of the learned covariance (``prior="corpus"``).
    trend : {"material", "none"}, keyword-only
        The prior's mean the reconstruction uses by default (recorded in ``meta``; see
        ``core.reconstruction.lincomb.lincomb_method``).
    channel_correlation : float, keyword-only
        Prior correlation of the channels' table coefficients the fit uses by default (recorded
        in ``meta``; see ``core.reconstruction.lincomb_fit.fit_tables``).
    rng : numpy Generator, keyword-only
    name : str, keyword-only

    Returns
    -------
    Plan
        ``data["weights"]`` (n,), ``data["table_norms"]`` (q,) and with ``prior="corpus"``
        ``data["prior_factor"]`` (q, q), q = 3·M atoms (6·M for ``tables-squared``); ``meta``
        adds ``channel_correlation``, ``prior``, ``trend``, ``prior_mix`` and the effective
        number of coefficients per channel at the leverage ridge (``leverage_dof``).
    """
    grid = corpus.grid
    meta["channel_correlation"] = float(channel_correlation)
    meta["prior"] = prior
    meta["trend"] = trend
    if rows.size > n:
        rows, weights = _subset(rows, weights, n, rng)
    lev = bin_leverage(corpus, ridge=leverage_ridge, objective=objective)[0]
    meta["leverage_dof"] = float(lev.sum())
    bins, channels = rows_to_plan_arrays(rows, grid.size)
    norms = table_gram(corpus, squares=squares, objective=objective)[1]
    data = {"weights": weights, "table_norms": norms}
    if prior == "corpus":
        meta["prior_mix"] = float(prior_mix)
        data["prior_factor"] = prior_factor(
            corpus, mix=prior_mix, squares=squares, objective=objective
        )
    return Plan(name, "lincomb", grid, bins, channels, data=data, meta=meta)


def materials_plan(
    corpus: Any,
    n: int,
    rows: np.ndarray,
    weights: np.ndarray,
    meta: dict[str, Any],
    *,
    scaling: str = "unit",
    swaps: int = 0,
    candidates: int = 64,
    screen: int = 1024,
    rng: np.random.Generator,
    progress: SwapProgress | None = None,
    name: str,
) -> Plan:
    """The materials model's plan from drawn rows (:func:`build_plan`'s half for it).

    Rows black in every material are dropped (unless that leaves fewer than ``n``), the
    weighted rows are scaled (``scaling``) and ``n`` of them chosen by greedy swaps
    (:func:`core.reconstruction.lincomb_rows.select_rows`; with ``swaps=0`` at random).

    Parameters
    ----------
    corpus : Corpus
    n : int
    rows, weights : ndarray, shape (k,)
        Sorted rows and their fit weights (``core.reconstruction.lincomb_rows.draw_rows``).
    meta : dict
        :func:`build_plan`'s meta; extended in place.
    scaling : str, keyword-only
        A key of ``core.reconstruction.lincomb_rows.SCALINGS``, applied to the weighted rows for
        the swap criterion. With ``objective="cosine"`` the rows carry cos θi·cos θo already:
        ``"cosine"`` would weigh them twice.
    swaps, candidates, screen : int, keyword-only
        Passed to ``select_rows``; ``swaps=0`` keeps the random draw: on the MERL corpus swaps
        cut cond(XᵀX) of the unit rows but did not lower the held-out error, and took minutes
        (``docs/study-lincomb-pca.md``).
    rng : numpy Generator, keyword-only
    progress : callable(done, total, condition), keyword-only
    name : str, keyword-only

    Returns
    -------
    Plan
        ``data["weights"]`` (n,); ``meta`` adds the swap options, the candidate ``pool`` and the
        condition numbers of the scaled rows (``condition``) and of the weighted rows the fit
        solves (``condition_fit``).
    """
    grid = corpus.grid
    X = corpus_rows(corpus, rows) * weights[:, None]
    keep = np.linalg.norm(X, axis=1) > 0
    if keep.sum() >= n:  # drop rows black in every material, unless the draw is the plan
        rows, weights, X = rows[keep], weights[keep], X[keep]
    S = scale_rows(X, rows, grid, scaling)
    picked = select_rows(
        S,
        n,
        swaps=swaps,
        candidates=candidates,
        screen=screen,
        normalise=SCALINGS[scaling],
        rng=rng,
        progress=progress,
    )
    bins, channels = rows_to_plan_arrays(rows[picked], grid.size)
    scaled = _unit_rows(S[picked]) if SCALINGS[scaling] else S[picked]
    meta.update(
        scaling=scaling,
        swaps=int(swaps),
        candidates=int(candidates),
        screen=int(screen),
        pool=int(rows.size),
        condition=condition(scaled),
        condition_fit=condition(X[picked]),
    )
    data = {"weights": weights[picked]}
    return Plan(name, "lincomb", grid, bins, channels, data=data, meta=meta)


def _subset(
    rows: np.ndarray, weights: np.ndarray, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` of the sorted rows at random (with their weights), still sorted."""
    keep = np.sort(rng.choice(rows.size, size=n, replace=False))
    return rows[keep], weights[keep]
