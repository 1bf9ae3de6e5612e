"""Reconstruction methods: from the measured bins of a session to a full table.

Every method has the same signature, ``fn(measured, *, plan, corpus, **options)``:
``measured`` is a :class:`TabulatedBrdf` holding values where they were measured and
NaN elsewhere (per channel), and the result is a full table on the same grid's valid bins;
:func:`reconstruct` extends it to every bin a valid direction pair reaches (NaN only at the
others). Methods register themselves in :data:`METHODS`.
"""

from __future__ import annotations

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
        Unknown method, or a method missing what it needs (a plan, a corpus).
    """
    load_methods()
    check_choice("method", name, sorted(METHODS))
    out = METHODS[name](measured, plan=plan, corpus=corpus, **options)
    grid = measured.grid
    # A BRDF is not negative, and a MERL file would store a negative value as "unmeasured".
    negative = int(np.count_nonzero(grid.valid & (out.values < 0)))
    values = np.where(grid.valid, np.maximum(out.values, 0.0), np.nan)
    # Every bin a valid direction pair reaches holds a value, as a tabulated material does.
    values = extend_to_reachable(values, grid)
    meta = {**measured.meta, **out.meta, "method": name, "negatives_clipped": negative}
    return TabulatedBrdf(values, name=measured.name, meta=meta)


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


@method("pullpush")
def pullpush_method(
    measured: TabulatedBrdf,
    *,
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
    w = np.isfinite(measured.values) & grid.valid
    if not w.any():
        raise ConfigError("nothing measured to interpolate")
    if empty := [name for c, name in enumerate("RGB") if not w[c].any()]:
        raise ConfigError(f"nothing measured in channel {', '.join(empty)}: pull-push needs some")
    opts = {"extrapolate": extrapolate, "passes": passes}
    if domain == "log-offset":
        if not eps > 0:
            raise ConfigError(f"eps must be > 0, got {eps}")
        f = np.where(w, np.maximum(np.nan_to_num(measured.values, nan=0.0), 0.0), 0.0)
        med = np.array([np.median(f[c][w[c]]) if w[c].any() else 0.0 for c in range(3)])
        off = np.where(med > 0, eps * med, 1e-6).reshape(3, 1, 1, 1)
        logf = np.where(w, np.log(f + off), 0.0)
        if (w == w[:1]).all():  # the usual case: one pyramid pass fills all channels
            filled = pull_push(logf, w[0].astype(float), **opts)
        else:
            filled = np.stack([pull_push(logf[c], w[c].astype(float), **opts) for c in range(3)])
        out = np.maximum(np.exp(filled) - off, 0.0)
        return TabulatedBrdf(np.where(grid.valid, out, np.nan), name=measured.name)
    mapped = to_domain(measured.values, grid, domain)
    out = np.empty(mapped.shape)
    for c in range(3):
        out[c] = pull_push(np.where(w[c], mapped[c], 0.0), w[c].astype(float), **opts)
    return TabulatedBrdf(from_domain(out, grid, domain), name=measured.name)
