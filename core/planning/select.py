"""Choosing a photo plan's arm angles: greedy, then exchange, by leave-one-material-out error.

The reconstruction a plan is made for (``core.reconstruction.footprint_fit``) is a weighted
non-negative least-squares fit of the corpus tables, so everything it does with a set S of
photos is in Gram matrices of the tables over the rows S gives: the seen bins (weight
cos²·n/(n + n₀), nearly cos² from one sample on) and one footprint equation per θd the photos'
mirror points cover. A corpus material m is itself a table, so the fit of m from the *other*
materials' tables, and its error over the whole table, are blocks of the same matrices: no table
is ever built while choosing. The rows are what a photo sees of each table (its cell means, with
the fit's ``cell_mean_rows``), the error is over the tables themselves.

- :func:`greedy` adds, K times, the candidate arm angle whose photo lowers the mean
  leave-one-out cosine-weighted error of the fit most (over ``loo`` corpus materials: each is
  fitted from the others, so the plan is not tuned to a material it then measures); the score
  is that of the *global* fit (one NNLS per material and channel; the local fits' 90 would make
  it 90 times slower) from the union of the bins the photos see (:class:`Scorer`: a bin seen
  twice weighs as much as once, as it nearly does in the fit, so a repeated photo gains
  nothing).
- :func:`exchange` then moves each angle to the best candidate within ``window_deg`` of it while
  that lowers the score.
- :func:`predict` fits every corpus material (or ``n`` of them) from the others with the whole
  method — global and local fits — from the plan's ideal, noiseless rows and scores the tables
  in the three metrics and the relative RMS below the grazing limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from core.errors import ConfigError
from core.planning.photo_plan import Coverage
from core.reconstruction.footprint_fit import (
    Layout,
    Options,
    add_rows,
    channel_tables,
    correct_peak,
    count_weight,
    estimate,
    nnls_gram,
    peak_part,
    peak_rows,
    peak_share,
    share_weights,
    solve,
)

#: Called as ``(done, total, what)``.
Progress = Callable[[int, int, str], None]
#: Leave-one-out materials a score averages over by default.
LOO_MATERIALS = 16
#: How far (degrees) the exchange pass moves an angle.
EXCHANGE_WINDOW_DEG = 10.0
#: A material's error counts at most this much in the score (a hopeless one does not steer).
ERROR_CAP = 1.0


def pick_materials(n_materials: int, n: int | None) -> np.ndarray:
    """``n`` material rows spread evenly over the corpus (all for None, 0 or ≥ the size)."""
    if not n or n >= n_materials:
        return np.arange(n_materials)
    return np.unique(np.linspace(0, n_materials - 1, n).round().astype(np.intp))


class Tables:
    """The corpus tables at the valid bins, per channel, made once for every score and prediction.

    Attributes
    ----------
    own : list of ndarray (M, n_valid) float32, column-major
        The tables themselves (what an estimate is made of, and scored against).
    seen : list of ndarray (M, n_valid) float32
        What a photo sees of them, the fit's rows: their cell means with ``cell_mean_rows``,
        else ``own``.
    cell_mean_rows : bool
    """

    def __init__(self, corpus, layout: Layout, *, cell_mean_rows: bool) -> None:
        self.cell_mean_rows = cell_mean_rows
        # Column-major: an estimate takes each θd slice's columns, 96 contiguous floats each.
        self.own = [np.asfortranarray(channel_tables(corpus, c, layout.valid)) for c in range(3)]
        self.seen = (
            [channel_tables(corpus, c, layout.valid, cell_mean=True) for c in range(3)]
            if cell_mean_rows
            else self.own
        )

    def check(self, options: Options) -> None:
        if options.cell_mean_rows != self.cell_mean_rows:
            raise ValueError("these tables were made for the other cell_mean_rows")


class Scorer:
    """The leave-one-out score of sets of candidate photos: the global fit's error.

    Every bin a set's photos see (at or above the footprint) is one row of weight cw², the
    fit's weight n/(n + n₀) at n ≥ 1 (``core.reconstruction.footprint_fit.count_weight``), so
    the Gram of a set is that of the *union* of its photos' bins: a photo that repeats another
    adds nothing. :meth:`grow` keeps a set's union and Gram and scores each candidate's new
    bins on top of it.

    Parameters
    ----------
    corpus : Corpus
    cov : Coverage
        The candidates.
    layout : Layout
    loo : ndarray of int
        The materials each score leaves out in turn.
    options : Options
    tables : Tables, keyword-only
        Made here when not given.
    """

    def __init__(
        self,
        corpus,
        cov: Coverage,
        layout: Layout,
        loo,
        options: Options,
        *,
        tables: Tables | None = None,
    ) -> None:
        self.layout = layout
        self.options = options
        self.loo = np.asarray(loo, dtype=np.intp)
        self.M = len(corpus)
        self.fp_td = np.asarray(cov.footprint_theta_d, dtype=np.int64)
        counts = cov.counts.tocsr()
        self.cols = []
        for p in range(counts.shape[0]):
            c = counts.indices[counts.indptr[p] : counts.indptr[p + 1]]
            self.cols.append(c[~layout.sub[c]])
        # The rows see what a measurement sees of each table (its cell means, with the fit's
        # cell_mean_rows); the error is the tables' own.
        tables = tables or Tables(corpus, layout, cell_mean_rows=options.cell_mean_rows)
        tables.check(options)
        self.A = tables.seen
        self.w = layout.cw**2
        self.table = np.zeros((3, self.M, self.M))
        self.fp_row = np.zeros((3, layout.grid.n_td, self.M))
        for c, A in enumerate(self.A):
            own = tables.own[c]
            for s in range(0, own.shape[1], 1 << 16):
                B = own[:, s : s + (1 << 16)].astype(np.float64) * layout.cw[s : s + (1 << 16)]
                self.table[c] += B @ B.T
            for d, g in enumerate(layout.groups):
                if g.size:
                    self.fp_row[c, d] = A[:, g].astype(np.float64) @ layout.group_w[d]
        self.fp_weight = np.array(
            [layout.group_weight(d, options.footprint_weight) for d in range(layout.grid.n_td)]
        )
        self.evaluations = 0

    def bins_gram(self, cols: np.ndarray) -> np.ndarray:
        """(3, M, M): Σ cw²·aaᵀ over columns ``cols``."""
        G = np.zeros((3, self.M, self.M))
        if cols.size:
            for c, A in enumerate(self.A):
                B = A[:, cols].astype(np.float64)
                G[c] = (B * self.w[cols]) @ B.T
        return G

    def fp_gram(self, d: int) -> np.ndarray:
        r = self.fp_row[:, d]
        return self.fp_weight[d] * r[:, :, None] * r[:, None, :]

    def union(self, rows: Sequence[int]) -> tuple[np.ndarray, np.ndarray, set[int]]:
        """(seen mask over the valid bins, the Gram of the union, its footprint θd)."""
        seen = np.zeros(self.layout.valid.size, dtype=bool)
        for r in rows:
            seen[self.cols[r]] = True
        G = self.bins_gram(np.flatnonzero(seen))
        fps = {int(self.fp_td[r]) for r in rows if self.fp_td[r] >= 0}
        for d in fps:
            G = G + self.fp_gram(d)
        return seen, G, fps

    def added(self, seen: np.ndarray, fps: set[int], p: int) -> np.ndarray:
        """What candidate ``p`` adds to a union: its unseen bins' Gram and a new footprint."""
        cols = self.cols[p]
        G = self.bins_gram(cols[~seen[cols]])
        d = int(self.fp_td[p])
        if d >= 0 and d not in fps:
            G = G + self.fp_gram(d)
        return G

    def errors(self, G: np.ndarray) -> np.ndarray:
        """Per leave-one-out material, the global fit's cosine-weighted RMS over the table."""
        out = np.empty(self.loo.size)
        T = self.table
        allm = np.arange(self.M)
        for i, m in enumerate(self.loo):
            o = allm[allm != m]
            num = den = 0.0
            for c in range(3):
                Go, h = G[c][np.ix_(o, o)], G[c][o, m]
                e = np.full(o.size, 1.0 / o.size)
                q = float(e @ Go @ e)
                s = float(e @ h) / q if q > 0 else 1.0
                prior = e * (s if s > 0 and math.isfinite(s) else 1.0)
                a = nnls_gram(Go, h, self.options.global_ridge, prior)
                Tc = T[c]
                num += float(a @ Tc[np.ix_(o, o)] @ a - 2.0 * a @ Tc[o, m] + Tc[m, m])
                den += float(Tc[m, m])
            out[i] = math.sqrt(max(num, 0.0) / den) if den > 0 else 0.0
        self.evaluations += 1
        return out

    def score_gram(self, G: np.ndarray) -> float:
        """Mean over the leave-one-out materials of the error (each capped at :data:`ERROR_CAP`)."""
        return float(np.mean(np.minimum(self.errors(G), ERROR_CAP)))

    def score(self, rows: Sequence[int]) -> float:
        return self.score_gram(self.union(rows)[1])


def greedy(
    scorer: Scorer,
    k_max: int,
    *,
    progress: Progress | None = None,
) -> tuple[list[int], list[float]]:
    """Add the best candidate ``k_max`` times; the order and the score after each step."""
    n = len(scorer.cols)
    chosen: list[int] = []
    scores: list[float] = []
    seen, G, fps = scorer.union([])
    for step in range(k_max):
        best, best_s, best_add = -1, math.inf, None
        for p in range(n):
            if p in chosen:
                continue
            add = scorer.added(seen, fps, p)
            s = scorer.score_gram(G + add)
            if s < best_s - 1e-12:
                best, best_s, best_add = p, s, add
            if progress is not None:
                progress(step * n + p + 1, k_max * n, f"greedy photo {step + 1}")
        if best < 0:
            break
        chosen.append(best)
        scores.append(best_s)
        G = G + best_add
        seen[scorer.cols[best]] = True
        if scorer.fp_td[best] >= 0:
            fps.add(int(scorer.fp_td[best]))
    return chosen, scores


def exchange(
    scorer: Scorer,
    rows: Sequence[int],
    angles_deg: np.ndarray,
    *,
    window_deg: float = EXCHANGE_WINDOW_DEG,
    passes: int = 1,
    progress: Progress | None = None,
) -> tuple[list[int], float]:
    """Move each photo to the best candidate within ``window_deg`` while the score falls."""
    rows = [int(r) for r in rows]
    current = scorer.score(rows)
    for _ in range(max(passes, 0)):
        improved = False
        for i in range(len(rows)):
            rest = rows[:i] + rows[i + 1 :]
            seen, G, fps = scorer.union(rest)
            near = np.flatnonzero(np.abs(angles_deg - angles_deg[rows[i]]) <= window_deg + 1e-9)
            for p in near:
                if int(p) in rows:
                    continue
                s = scorer.score_gram(G + scorer.added(seen, fps, int(p)))
                if s < current - 1e-9:
                    rows[i], current, improved = int(p), s, True
            if progress is not None:
                progress(i + 1, len(rows), f"exchange ({len(rows)} photos)")
        if not improved:
            break
    return rows, current


# -- the whole method's predicted error ------------------------------------------------------------


def _parts(est: np.ndarray, truth: np.ndarray, cw: np.ndarray, below: np.ndarray) -> np.ndarray:
    """Sums of squares: relative (num, den), cosine (num, den), log (num), below grazing (2)."""
    d = est - truth
    logd = np.log1p(np.clip(est, 0, None) * cw) - np.log1p(np.clip(truth, 0, None) * cw)
    return np.array(
        [
            np.sum(d * d),
            np.sum(truth * truth),
            np.sum((d * cw) ** 2),
            np.sum((truth * cw) ** 2),
            np.sum(logd * logd),
            np.sum(d[below] ** 2),
            np.sum(truth[below] ** 2),
        ]
    )


def corrected(
    est: np.ndarray,
    m: int,
    P: np.ndarray,
    channel: int,
    peak: Any,
    views: tuple,
    layout: Layout,
) -> np.ndarray:
    """:func:`core.reconstruction.footprint_fit.correct_peak` of a prediction ``est`` (n_valid,)
    for material ``m``, whose pixels near the peak saw ``P[m]``."""
    _, inside, n_view, _ = views
    full = np.full(layout.grid.size, np.nan)
    full[layout.valid] = est
    y = np.full(peak.bins.size, np.nan)
    n = np.zeros(peak.bins.size)
    y[inside], n[inside] = P[m], n_view
    return correct_peak(full, y, n, peak, channel, layout)[layout.valid]


def predict(
    corpus,
    cov: Coverage,
    rows: Sequence[int],
    layout: Layout,
    options: Options,
    *,
    materials: np.ndarray | None = None,
    grazing_deg: float,
    tables: Tables | None = None,
    progress: Progress | None = None,
    peak: Any = None,
) -> dict:
    """Each material fitted by the whole method from the others, from the rows ``rows`` give.

    ``tables`` (:class:`Tables`, made here when not given) lets several predictions share the
    corpus tables. ``peak`` (:class:`core.acquisition.pixel_view.PeakView` of these photos on
    the rig) makes the rows near the peak what the pixels there see, as the reconstruction of a
    session and the ideal do (:func:`core.reconstruction.footprint_fit.fit`'s ``peak``).

    Returns
    -------
    dict
        ``{"materials": n, "per_material": {name: {metric: value}}, metric: {"median", "mean",
        "max"}}`` for ``cosine_weighted_rms``, ``relative_rms``,
        ``relative_rms_below_grazing``, ``log_rmse``.
    """
    M = len(corpus)
    mats = np.arange(M) if materials is None else np.asarray(materials, dtype=np.intp)
    if M < 2:
        raise ConfigError("a leave-one-out prediction needs a corpus of at least 2 materials")
    rows = list(rows)
    n_td = layout.grid.n_td
    counts = cov.counts[rows].tocsr()
    total = np.asarray(counts.sum(axis=0)).ravel().astype(np.float64)
    fp_d = sorted({int(cov.footprint_theta_d[r]) for r in rows if cov.footprint_theta_d[r] >= 0})
    below = layout.grid.theta_d_below(grazing_deg)[layout.i_td]
    parts = np.zeros((mats.size, 7))
    n_valid = layout.valid.size
    allm = np.arange(M)
    tables = tables or Tables(corpus, layout, cell_mean_rows=options.cell_mean_rows)
    tables.check(options)
    views = None
    if peak is not None and peak.bins.size:
        cols, inside = layout.columns(peak.bins)
        in_view = np.zeros(n_valid, dtype=bool)
        in_view[cols] = True
        total = total.copy()
        total[in_view] = 0.0  # those bins' rows are the view's, below
        n_view = peak.pixels[inside].astype(np.float64)
        views = (cols, inside, n_view, layout.i_td[cols])
    for c in range(3):
        A, seen = tables.own[c], tables.seen[c]
        Gd = np.zeros((n_td, M, M))
        Gp = np.zeros((n_td, M, M))  # the part of Gd from the peak's rows
        for d in range(n_td):
            s = layout.slices[d]
            s = s[total[s] > 0]
            if s.size:
                B = seen[:, s].astype(np.float64)
                add_rows(Gd, Gp, layout, d, B, count_weight(total[s]) * layout.cw[s] ** 2, s)
        Gf = np.zeros((n_td, M, M))
        if views is not None:
            cols, inside, n_view, td_view = views
            P = peak_rows(corpus, c, peak, inside)
            P = np.where(np.isfinite(P), P, seen[:, cols])
            share = peak_share(peak, c, layout)[cols]
            sub = layout.sub[cols]
            for d in np.unique(td_view):
                k = td_view == d
                rows_d = k & ~sub  # at and above the footprint: rows like any other
                if rows_d.any():
                    w = count_weight(n_view[rows_d]) * layout.cw[cols[rows_d]] ** 2
                    add_rows(Gd, Gp, layout, d, P[:, rows_d], w, cols[rows_d])
                fp = k & (share > 0)
                if fp.any() and options.footprint_weight > 0:
                    wr = share_weights(layout, d, share[fp], options.footprint_weight)
                    Gf[d] = (P[:, fp] * wr) @ P[:, fp].T
        else:
            for d in fp_d:
                if layout.groups[d].size and options.footprint_weight > 0:
                    r = seen[:, layout.groups[d]].astype(np.float64) @ layout.group_w[d]
                    Gf[d] = layout.group_weight(d, options.footprint_weight) * np.outer(r, r)
        for i, m in enumerate(mats):
            o = allm[allm != m]
            Gs = Gd[:, o][:, :, o]
            hs = Gd[:, o, m]
            Fs = Gf[:, o][:, :, o]
            fs = Gf[:, o, m]
            Go = Gs.sum(axis=0) + Fs.sum(axis=0)
            h = hs.sum(axis=0) + fs.sum(axis=0)
            e = np.full(o.size, 1.0 / o.size)
            q = float(e @ Go @ e)
            sc = float(e @ h) / q if q > 0 else 1.0
            prior = e * (sc if sc > 0 and math.isfinite(sc) else 1.0)
            part = peak_part(layout, Gp[:, o][:, :, o], Gp[:, o, m])
            coefs = solve(Gs, hs, Fs, fs, layout.td_deg, prior, options, **part)
            # The tables' own coefficients with material m's at 0: no copy of the others.
            padded = []
            for a in coefs:
                if a is None:
                    padded.append(None)
                    continue
                full = np.zeros((*a.shape[:-1], M))
                full[..., o] = a
                padded.append(full)
            est = estimate(A, layout, *padded)
            if views is not None and options.peak_correction:  # as the fit does
                est = corrected(est, m, P, c, peak, views, layout)
            parts[i] += _parts(est, A[m].astype(np.float64), layout.cw, below)
            if progress is not None:
                progress(c * mats.size + i + 1, 3 * mats.size, "leave-one-out prediction")
    per = {}
    for i, m in enumerate(mats):
        p = parts[i]
        per[corpus.names[m]] = {
            "relative_rms": math.sqrt(p[0] / p[1]) if p[1] > 0 else 0.0,
            "cosine_weighted_rms": math.sqrt(p[2] / p[3]) if p[3] > 0 else 0.0,
            "log_rmse": math.sqrt(p[4] / (3 * n_valid)),
            "relative_rms_below_grazing": math.sqrt(p[5] / p[6]) if p[6] > 0 else 0.0,
        }
    out: dict = {"materials": int(mats.size), "noise": 0.0}
    for key in ("cosine_weighted_rms", "relative_rms", "relative_rms_below_grazing", "log_rmse"):
        v = np.array([per[n][key] for n in per])
        out[key] = {
            "median": float(np.median(v)),
            "mean": float(np.mean(v)),
            "max": float(np.max(v)),
        }
    out["per_material"] = per
    return out
