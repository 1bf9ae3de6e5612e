"""Reconstruction methods: from the measured bins of a session to a full table.

Every method has the same signature, ``fn(measured, *, plan, corpus, **options)``:
``measured`` is a :class:`TabulatedBrdf` holding values where they were measured and
NaN elsewhere (per channel), and the result is a full table on the same grid's valid bins;
:func:`reconstruct` extends it to every bin a valid direction pair reaches (NaN only at the
others). Methods register themselves in :data:`METHODS`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

from core.brdf import TabulatedBrdf
from core.errors import ConfigError, check_choice
from core.plans import Plan
from core.reconstruction.cwb import from_domain, to_domain
from core.reconstruction.pullpush import pull_push
from core.tabulate import extend_to_reachable

Method = Callable[..., TabulatedBrdf]
METHODS: dict[str, Method] = {}
#: Methods that combine corpus tables, and so need a corpus.
CORPUS_METHODS = ("lincomb", "pca", "footprint-fit")
#: Samples at which pull-push trusts a measured bin fully: fewer give it weight n/FULL_COUNT,
#: so the pyramid blends a bin one or two pixels fell in (a photo's ragged edge, noisy and
#: off-centre in its bin) with its neighbours instead of pinning the table to it.
FULL_COUNT = 4


def method(name: str) -> Callable[[Method], Method]:
    """Register a reconstruction method under ``name``."""

    def register(fn: Method) -> Method:
        METHODS[name] = fn
        return fn

    return register


def reconstruct(
    name: str,
    measured: TabulatedBrdf,
    *,
    plan: Plan | None = None,
    corpus: Any = None,
    **options: Any,
) -> TabulatedBrdf:
    """Run the reconstruction method ``name`` (see :data:`METHODS`).

    The result is clipped at 0 (``meta["negatives_clipped"]`` counts the valid bins a
    combination or an interpolation had taken below it), holds a value at every bin a valid
    direction pair reaches (:func:`core.tabulate.extend_to_reachable`; NaN elsewhere), and keeps
    the measured table's meta (its plan, session) beside the method's.

    Raises
    ------
    ConfigError
        Unknown method, an option no method takes (a misspelling would otherwise be dropped
        silently: every method takes every method's options, and ignores those not its own),
        or a method missing what it needs (a plan, a corpus).
    """
    load_methods()
    check_choice("method", name, sorted(METHODS))
    known = option_names()
    for key in options:
        check_choice("reconstruction option", key, known)
    out = METHODS[name](measured, plan=plan, corpus=corpus, **options)
    grid = measured.grid
    # A BRDF is not negative, and a MERL file would store a negative value as "unmeasured".
    negative = int(np.count_nonzero(grid.valid & (out.values < 0)))
    values = np.where(grid.valid, np.maximum(out.values, 0.0), np.nan)
    # Every bin a valid direction pair reaches holds a value, as a tabulated material does.
    values = extend_to_reachable(values, grid)
    meta = {**measured.meta, **out.meta, "method": name, "negatives_clipped": negative}
    return TabulatedBrdf(values, name=measured.name, meta=meta)


def option_names() -> list[str]:
    """The keyword options the registered methods take, sorted (``plan`` and ``corpus``
    apart)."""
    names = set()
    for fn in METHODS.values():
        for p in inspect.signature(fn).parameters.values():
            if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name not in ("plan", "corpus"):
                names.add(p.name)
    return sorted(names)


def load_methods() -> None:
    # Methods living in other modules register on import; importing here avoids cycles.
    from core.reconstruction import cwb_solve, footprint_fit, lincomb, pca  # noqa: F401


def sample(
    truth: TabulatedBrdf,
    plan: Plan,
    *,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> TabulatedBrdf:
    """What a scan at ``plan`` would measure of ``truth``: its values there, NaN elsewhere.

    Parameters
    ----------
    truth : TabulatedBrdf
    plan : Plan
        Must be on the same grid.
    noise : float, keyword-only
        Relative standard deviation of multiplicative Gaussian noise, e.g. 0.02 for 2 %.
    rng : numpy Generator, keyword-only
        Needed when ``noise > 0``.
    """
    if plan.grid != truth.grid:
        raise ConfigError(f"plan {plan.name} is on a {plan.grid} grid, the BRDF on {truth.grid}")
    if not noise >= 0:
        raise ConfigError(f"noise is a relative standard deviation ≥ 0, not {noise:g}")
    mask = plan.channel_mask()
    values = np.where(mask, truth.values, np.nan)
    if noise > 0:
        if rng is None:
            raise ValueError("noise needs an rng")
        values = values * (1.0 + noise * rng.standard_normal(values.shape))
    return TabulatedBrdf(values, name=truth.name, meta={"plan": plan.name, "noise": noise})


def sample_counts(measured: TabulatedBrdf, counts: Any, plan: Plan | None) -> np.ndarray:
    """Samples per bin and channel, (3, grid.size) float64: ≥ 1 where measured, 0 elsewhere.

    Parameters
    ----------
    measured : TabulatedBrdf
        NaN where not measured.
    counts : array or None
        Samples per bin, ``grid.shape``/``(grid.size,)`` or per channel ``(3, *grid.shape)``/
        ``(3, grid.size)``; None: a photo plan's expected counts (``photo_bins``,
        ``photo_counts``), else 1 per measured bin. Counts below 1 at a measured bin count 1.
    plan : Plan or None

    Raises
    ------
    ConfigError
        ``counts`` of a shape that does not fit the grid.
    """
    grid = measured.grid
    finite = np.isfinite(measured.values).reshape(3, -1)
    if counts is None and plan is not None and "photo_counts" in plan.data:
        counts = np.zeros(grid.size)
        b = np.asarray(plan.data.get("photo_bins", []), dtype=np.int64)
        c = np.asarray(plan.data["photo_counts"], dtype=np.float64)
        if b.shape == c.shape and (b.size == 0 or (b.min() >= 0 and b.max() < grid.size)):
            np.add.at(counts, b, c)
        else:
            counts = None
    if counts is None:
        n = np.ones((3, grid.size))
    else:
        n = np.asarray(counts, dtype=np.float64)
        if n.shape == grid.shape or n.shape == (grid.size,):
            n = np.broadcast_to(n.reshape(1, -1), (3, grid.size))
        elif n.shape in ((3, *grid.shape), (3, grid.size)):
            n = n.reshape(3, -1)
        else:
            raise ConfigError(
                f"counts of shape {n.shape} do not fit the {grid} grid "
                f"(expected {grid.shape} or (3, {', '.join(map(str, grid.shape))}))"
            )
        n = np.where(np.isfinite(n) & (n >= 1), n, 1.0)
    return np.where(finite, n, 0.0)


@method("pullpush")
def pullpush_method(
    measured: TabulatedBrdf,
    *,
    plan: Plan | None = None,
    counts: Any = None,
    full_count: float = FULL_COUNT,
    domain: str = "log-offset",
    eps: float = 0.01,
    extrapolate: bool = True,
    passes: int = 4,
    **_: Any,
) -> TabulatedBrdf:
    """Pull-push (Gortler et al. 1996) per channel from the measured bins.

    Parameters
    ----------
    measured : TabulatedBrdf
    plan : Plan, keyword-only
        Its expected counts stand in for ``counts`` when a photo plan has them.
    counts : array or None, keyword-only
        Samples per bin (:func:`sample_counts`); None: a photo plan's expected counts, else
        every measured bin fully trusted.
    full_count : float, keyword-only
        A bin of n samples has weight min(1, n/``full_count``) (:data:`FULL_COUNT`; 1: every
        measured bin fully).
    domain : {"log-offset", "linear", "cosine", "log"}, keyword-only
        Where to interpolate; the result is mapped back. ``log-offset`` (default):
        ln(f + ε) with ε = ``eps`` × the channel's median measured value, which
        evens out the specular peak and the diffuse floor. The others are
        ``core.reconstruction.cwb.to_domain``'s.
    eps : float, keyword-only
        The offset of ``log-offset`` as a fraction of the median (> 0).
    extrapolate, passes : keyword-only
        Passed to :func:`core.reconstruction.pullpush.pull_push` (edge extrapolation toward the
        horizon; residual passes against a smooth prior).

    Bins that are physically invalid carry no information and get weight 0; φd wraps.
    """
    grid = measured.grid
    if not full_count >= 1:
        raise ConfigError(f"full_count must be at least 1, got {full_count}")
    n = sample_counts(measured, counts, plan).reshape(3, *grid.shape)
    w = (n > 0) & grid.valid
    if not w.any():
        raise ConfigError("nothing measured to interpolate")
    if empty := [name for c, name in enumerate("RGB") if not w[c].any()]:
        raise ConfigError(f"nothing measured in channel {', '.join(empty)}: pull-push needs some")
    opts = {"extrapolate": extrapolate, "passes": passes}
    counted = counts is not None or (plan is not None and "photo_counts" in plan.data)
    weight = np.where(w, np.minimum(n / float(full_count if counted else 1), 1.0), 0.0)
    if domain == "log-offset":
        if not eps > 0:
            raise ConfigError(f"eps must be > 0, got {eps}")
        f = np.where(w, np.maximum(np.nan_to_num(measured.values, nan=0.0), 0.0), 0.0)
        med = np.array([np.median(f[c][w[c]]) if w[c].any() else 0.0 for c in range(3)])
        off = np.where(med > 0, eps * med, 1e-6).reshape(3, 1, 1, 1)
        logf = np.where(w, np.log(f + off), 0.0)
        if (weight == weight[:1]).all():  # the usual case: one pyramid pass fills all channels
            filled = pull_push(logf, weight[0], **opts)
        else:
            filled = np.stack([pull_push(logf[c], weight[c], **opts) for c in range(3)])
        out = np.maximum(np.exp(filled) - off, 0.0)
        return TabulatedBrdf(np.where(grid.valid, out, np.nan), name=measured.name)
    mapped = to_domain(measured.values, grid, domain)
    out = np.empty(mapped.shape)
    for c in range(3):
        out[c] = pull_push(np.where(w[c], mapped[c], 0.0), weight[c], **opts)
    return TabulatedBrdf(from_domain(out, grid, domain), name=measured.name)
