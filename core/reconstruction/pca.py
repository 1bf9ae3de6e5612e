"""Log-mapped PCA of the corpus, after Nielsen, Jensen and Ramamoorthi 2015.

"On optimal, minimal BRDF sampling for reflectance acquisition" (SIGGRAPH Asia 2015) maps
every BRDF value to

    x = ln((f·w + ε) / (r·w + ε)),   w = max(cosθi·cosθo, W_MIN),

with r the per-row median of the corpus (a reference BRDF), builds a PCA basis of the mapped
corpus (mean μ plus k components), picks the sample directions that make the selected rows
of the basis well conditioned, and fits the scores with a ridge term derived from the PCA
variances. Here:

- rows are the physically valid (bin, channel) entries, D = 3·n_valid, all channels in one
  vector; a sample is a bin, measured in all three channels (as a camera does);
- ``mapping="njr"`` is the mapping above (ε = 1e-3 sr⁻¹ by default); ``mapping="log1p"`` is
  ε = 1, r = 0, i.e. ln(1 + f·w), the ``log`` domain of ``core.reconstruction.cwb`` and
  ``core.metrics``;
- the basis comes from the 96×96 Gram matrix of the centred mapped corpus (n ≪ D), is
  rebuilt from the corpus when needed and kept in memory per (corpus identity, mapping, ε);
- the fit is the MAP estimate under the prior c ~ N(0, diag(σ²)) (σ² the score variances)
  and Gaussian noise of variance η in the mapped domain:
  (QᵀQ + η·diag(1/σ²)) c = Qᵀ(y − μ). η = 0 is plain least squares.

The inverse mapping is f = (eˣ·(r·w + ε) − ε)/w, clipped at 0. ``W_MIN`` keeps grazing bins
(w → 0) from dividing by zero; it changes the mapping only where cosθi·cosθo < W_MIN.

:func:`build_plan` makes a plan of bins, :func:`pca_method` (registered as ``"pca"``) fits a
scan of it; measurements: ``docs/study-lincomb-pca.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from core.brdf import TabulatedBrdf
from core.errors import ConfigError, check_choice
from core.metrics import cosine_weights
from core.plans import ALL_CHANNELS, Plan
from core.reconstruction.lincomb import check_corpus
from core.reconstruction.lincomb_rows import (
    SwapProgress,
    condition,
    plan_rows,
    row_probabilities,
    select_rows,
    valid_rows,
)
from core.reconstruction.reconstruct import method

#: Mappings: name → (ε in sr⁻¹ or None for the ``eps`` option, use the median reference).
MAPPINGS = {"njr": (None, True), "log1p": (1.0, False)}
#: Floor of cosθi·cosθo in the mapping (dimensionless).
W_MIN = 1e-3
#: Default ε of the ``njr`` mapping, sr⁻¹ (Nielsen et al. use 0.001).
EPS = 1e-3

_BASES: dict[tuple, Basis] = {}


@dataclass(frozen=True, eq=False)
class Basis:
    """A PCA basis of the mapped corpus over its valid rows.

    Attributes
    ----------
    rows : ndarray of int64, shape (D,)
        Valid rows ``channel · grid.size + bin``, sorted.
    weight : ndarray of float32, shape (D,)
        w = max(cosθi·cosθo, W_MIN) per row.
    denom : ndarray of float32, shape (D,)
        r·w + ε per row, sr⁻¹.
    eps : float
        ε, sr⁻¹.
    mean : ndarray of float32, shape (D,)
        μ, the mean of the mapped corpus.
    components : ndarray of float32, shape (k_max, D)
        Orthonormal principal directions, by decreasing variance.
    sigma : ndarray of float64, shape (k_max,)
        Standard deviation of the corpus scores along each component.
    """

    rows: np.ndarray
    weight: np.ndarray
    denom: np.ndarray
    eps: float
    mean: np.ndarray
    components: np.ndarray
    sigma: np.ndarray

    def forward(self, f: np.ndarray, at: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Map BRDF values f (…, len(at)) in 1/sr at positions ``at`` of :attr:`rows`."""
        fw = np.clip(f, 0.0, None) * self.weight[at]
        return np.log((fw + self.eps) / self.denom[at])

    def inverse(self, x: np.ndarray) -> np.ndarray:
        """Mapped values x (D,) → BRDF values (D,) in 1/sr, ≥ 0."""
        f = (np.exp(x) * self.denom - self.eps) / self.weight
        return np.clip(f, 0.0, None)


def basis(corpus: Any, *, mapping: str = "njr", eps: float = EPS, chunk: int = 1 << 18) -> Basis:
    """The PCA basis of a corpus (computed once per corpus identity and mapping, then cached).

    Parameters
    ----------
    corpus : Corpus
    mapping : {"njr", "log1p"}, keyword-only
    eps : float, keyword-only
        ε of the ``njr`` mapping, sr⁻¹.
    chunk : int, keyword-only
        Rows per step of the Gram matrix (float64 temporaries ≈ chunk · n · 8 bytes).

    Returns
    -------
    Basis
        With ``len(corpus) − 1`` components at most (those of non-zero variance).
    """
    check_choice("mapping", mapping, MAPPINGS)
    fixed_eps, use_median = MAPPINGS[mapping]
    eps = float(fixed_eps if fixed_eps is not None else eps)
    key = (corpus.identity, mapping, eps)
    if key in _BASES:
        return _BASES[key]
    grid = corpus.grid
    rows = valid_rows(grid)
    rows.sort()
    weight = np.maximum(cosine_weights(grid).ravel()[rows % grid.size], W_MIN).astype(np.float32)
    flat = corpus.values.reshape(len(corpus), -1)
    F = np.empty((len(corpus), rows.size), dtype=np.float32)
    for i in range(len(corpus)):
        np.multiply(np.clip(flat[i, rows], 0.0, None), weight, out=F[i])
    ref = np.median(F, axis=0) if use_median else np.zeros(rows.size, np.float32)
    denom = (ref + np.float32(eps)).astype(np.float32)
    F += np.float32(eps)
    F /= denom
    np.log(F, out=F)
    mean = F.mean(axis=0)
    F -= mean
    G = np.zeros((len(corpus), len(corpus)))
    for s in range(0, rows.size, chunk):
        block = F[:, s : s + chunk].astype(np.float64)
        G += block @ block.T
    ev, V = np.linalg.eigh(G)
    order = np.argsort(ev)[::-1]
    ev, V = ev[order], V[:, order]
    k = int(np.sum(ev > ev[0] * 1e-10))
    s = np.sqrt(ev[:k])
    components = (V[:, :k].T.astype(np.float32) @ F) / s[:, None].astype(np.float32)
    b = Basis(rows, weight, denom, eps, mean, components, s / np.sqrt(max(len(corpus) - 1, 1)))
    _BASES.clear()  # one basis in memory at a time: at MERL size each is ~1.5 GB
    _BASES[key] = b
    return b


def fit_scores(Q: np.ndarray, y: np.ndarray, sigma: np.ndarray, *, eta: float = 0.0) -> np.ndarray:
    """MAP scores c of (QᵀQ + η·diag(1/σ²)) c = Qᵀ y.

    Parameters
    ----------
    Q : ndarray, shape (n, k)
        Basis rows at the measured rows.
    y : ndarray, shape (n,)
        Mapped measurements minus the mean.
    sigma : ndarray, shape (k,)
        Prior standard deviation of each score.
    eta : float, keyword-only
        Noise variance in the mapped domain (≈ (relative noise)² plus model error); 0 gives
        the least-squares (pseudo-inverse) solution.

    Returns
    -------
    ndarray, shape (k,)
    """
    Q = np.asarray(Q, dtype=np.float64)
    if eta <= 0:
        return np.linalg.pinv(Q) @ y
    A = Q.T @ Q + eta * np.diag(1.0 / np.asarray(sigma, dtype=np.float64) ** 2)
    return np.linalg.solve(A, Q.T @ np.asarray(y, dtype=np.float64))


def build_plan(
    corpus: Any,
    n: int = 100,
    *,
    k: int | None = None,
    mapping: str = "njr",
    eps: float = EPS,
    swaps: int = 0,
    candidates: int = 64,
    screen: int = 1024,
    pool: int = 20_000,
    mix: float = 0.9,
    rng: np.random.Generator,
    progress: SwapProgress | None = None,
    name: str | None = None,
) -> Plan:
    """A plan of ``n`` bins (each measured in R, G and B) for the PCA method.

    Bins are drawn from a random pool of valid bins and chosen by greedy swaps that lower the
    condition number of the selected rows of the first ``min(k, 3n)`` components scaled by
    their σ (so the directions that carry the corpus's variance count most).

    Parameters
    ----------
    corpus : Corpus
    n : int
        Bins to measure (3n scalar measurements).
    k : int or None, keyword-only
        Components the fit uses (default all, ``len(corpus) − 1``).
    mapping, eps : keyword-only
        See :func:`basis`.
    swaps, candidates, screen : int, keyword-only
        Passed to :func:`core.reconstruction.lincomb_rows.select_rows`. The default 0 keeps
        the random draw (swaps did not lower the held-out error: ``docs/study-lincomb-pca.md``).
    pool : int, keyword-only
        Candidate bins, drawn without replacement by
        ``core.reconstruction.lincomb_rows.row_probabilities`` (summed over channels).
    mix : float, keyword-only
        Energy share of that draw (0 uniform): the relative RMS error is decided at the
        specular peak, which a uniform draw rarely visits.
    rng : numpy Generator, keyword-only
    progress : callable(done, total, condition), keyword-only
    name : str, keyword-only
        Default ``"pca-<n>"``.

    Returns
    -------
    Plan
        method ``"pca"``, channels −1; ``meta`` holds the corpus identity and names, n, k,
        mapping, ε, the options and ``condition`` of the selected basis rows. No arrays: the
        basis is rebuilt from the corpus.
    """
    b = basis(corpus, mapping=mapping, eps=eps)
    k = b.sigma.size if k is None else min(int(k), b.sigma.size)
    k_sel = max(1, min(k, 3 * n))
    size = corpus.grid.size
    n_valid = b.rows.size // 3
    p = row_probabilities(corpus, mix=mix)[1].reshape(3, n_valid).sum(axis=0)
    cand = np.sort(rng.choice(n_valid, size=min(pool, n_valid), replace=False, p=p / p.sum()))
    # Rows of bin j in the three channels sit at j, j + n_valid, j + 2·n_valid of b.rows.
    at = cand[:, None] + n_valid * np.arange(3)[None, :]
    sigma = b.sigma[:k_sel, None, None].astype(np.float32)
    groups = np.moveaxis(b.components[:k_sel, at] * sigma, 0, -1)  # (pool, 3, k_sel)
    picked = select_rows(
        groups,
        n,
        swaps=swaps,
        candidates=candidates,
        screen=screen,
        normalise=False,
        rng=rng,
        progress=progress,
    )
    bins = b.rows[cand[picked]] % size
    meta = {
        "corpus": corpus.identity,
        "corpus_identity": corpus.identity,  # the key CWB plans keep it under too
        "corpus_names": list(corpus.names),
        "n": int(n),
        "k": int(k),
        "mapping": mapping,
        "eps": b.eps,
        "swaps": int(swaps),
        "pool": int(cand.size),
        "mix": float(mix),
        "condition": condition(groups[picked]),
    }
    channels = np.full(bins.shape, ALL_CHANNELS, dtype=np.int8)
    return Plan(name or f"pca-{n}", "pca", corpus.grid, bins, channels, meta=meta)


@method("pca")
def pca_method(
    measured: TabulatedBrdf,
    *,
    plan: Plan | None = None,
    corpus: Any = None,
    k: int | None = None,
    eta: float = 0.01,
    mapping: str | None = None,
    eps: float | None = None,
    **_: Any,
) -> TabulatedBrdf:
    """Fit the PCA scores to the measured rows and return the unmapped reconstruction.

    Parameters
    ----------
    measured : TabulatedBrdf
        Values at the measured rows, NaN elsewhere.
    plan : Plan, keyword-only
        Its rows are fitted where finite (without a plan: every finite valid row); its meta
        gives k, mapping and ε unless the options override them.
    corpus : Corpus, keyword-only
        Required; must be the plan's corpus.
    k : int, keyword-only
        Components to fit (default the plan's, else all).
    eta : float, keyword-only
        Noise variance in the mapped domain for the prior-regularised fit (see
        :func:`fit_scores`); 0.01 ≈ 10 % relative misfit, chosen on the study in
        ``docs/study-lincomb-pca.md``.
    mapping, eps : keyword-only
        See :func:`basis` (default the plan's, else ``njr``, :data:`EPS`).

    Returns
    -------
    TabulatedBrdf
        Full table (3, n_th, n_td, n_pd) in 1/sr (0 at invalid bins); ``meta`` holds the scores.
    """
    check_corpus(corpus, plan, measured.grid)
    pm = plan.meta if plan is not None else {}
    if k is not None and k < 1:
        raise ConfigError(f"k is a number of components ≥ 1, not {k}")
    if not eta >= 0:
        raise ConfigError(f"eta is a noise variance ≥ 0, not {eta}")
    plan_mapping = pm.get("mapping", "njr")
    mapping = mapping or plan_mapping
    if eps is None:  # the plan's ε belongs to the plan's mapping
        eps = pm.get("eps", EPS) if mapping == plan_mapping else EPS
    b = basis(corpus, mapping=mapping, eps=float(eps))
    k = min(int(k if k is not None else (pm.get("k") or b.sigma.size)), b.sigma.size)
    flat = measured.values.reshape(-1)
    rows = plan_rows(plan) if plan is not None else b.rows
    rows = rows[np.isfinite(flat[rows])]
    at = np.searchsorted(b.rows, rows)
    inside = (at < b.rows.size) & (b.rows[np.minimum(at, b.rows.size - 1)] == rows)
    at = at[inside]
    if at.size < 1:
        raise ConfigError("nothing measured at a physically valid bin to fit")
    y = b.forward(flat[b.rows[at]], at) - b.mean[at]
    Q = b.components[:k, at].T
    c = fit_scores(Q, y, b.sigma[:k], eta=eta)
    x = b.mean + c.astype(np.float32) @ b.components[:k]
    out = np.zeros(3 * corpus.grid.size)
    out[b.rows] = b.inverse(x)
    meta = {"scores": c.tolist(), "rows": int(at.size), "k": k, "eta": eta}
    return TabulatedBrdf(out.reshape(3, *corpus.grid.shape), name=measured.name, meta=meta)
