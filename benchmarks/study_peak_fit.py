"""footprint-fit's peak, variant by variant: corpus materials fitted from the others.

For every ``--every``-th material of the corpus (by name, from ``--first``): the ideal of a
photo plan on a rig (:func:`core.planning.ideal.ideal`, the truth seen through the pixels'
model, ``--noise`` a sample), then footprint-fit from the corpus without that material, once
per variant:

- ``before``: the peak's fits over the whole slice, no peak correction;
- ``own-fits``: the peak's own fits (θh < 1°), no correction;
- ``corrected``: the peak's own fits and the peak correction (the default), with its smoothness
  and pull from ``--smooth`` and ``--pull`` (several: one column each);
- ``gap``: the default fit with the peak's fits in the θd gaps between the photos interpolated
  beyond ``--gap`` peak windows (several: one column each; 0: copied from the nearer side).

Prints the cosine-weighted RMS per material and variant, then the median and mean; asserts
nothing. This is how the peak correction's strengths and the gap's reach were chosen without the
paper's four.

Run::

    .venv/bin/python benchmarks/study_peak_fit.py --plan P/photos-20.npz --corpus C \\
        [--rig sim] [--first 0] [--every 8] [--smooth 1] [--pull 0.1] [--gap 0,1]  # ~8 min
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import metrics, plans
from core.acquisition.pixel_view import what_pixels_see
from core.materials import corpus as corpus_mod
from core.planning import ideal as photo_ideal
from core.planning.photo_plan import PhotoPlan
from core.reconstruction import footprint_fit
from core.reconstruction.reconstruct import reconstruct
from devices.config import load_rig


class _Others:
    """A corpus without one material, its tables read from the whole corpus's (no copy)."""

    class _Values:
        def __init__(self, values, keep: np.ndarray) -> None:
            self.v, self.keep = values, keep
            self.shape = (keep.size, *values.shape[1:])

        def __getitem__(self, key):
            if isinstance(key, tuple):
                return self.v[(self.keep[key[0]], *key[1:])]
            return self.v[self.keep[key]]

    def __init__(self, corpus, m: int) -> None:
        self.grid, self.path = corpus.grid, corpus.path
        self.identity = f"{corpus.identity}-without-{m}"
        keep = np.array([i for i in range(len(corpus)) if i != m])
        self.values = self._Values(corpus.values, keep)

    def __len__(self) -> int:
        return self.values.shape[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", required=True, type=Path)
    ap.add_argument("--corpus", required=True, type=Path)
    ap.add_argument("--rig", default="sim")
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--every", type=int, default=8)
    ap.add_argument("--noise", type=float, default=photo_ideal.DEFAULT_NOISE)
    ap.add_argument("--smooth", default=str(footprint_fit.PEAK_SMOOTH))
    ap.add_argument("--pull", default=str(footprint_fit.PEAK_PULL))
    ap.add_argument("--gap", default="", help="peak windows, comma-separated")
    args = ap.parse_args(argv)
    corpus = corpus_mod.load(args.corpus)
    plan = plans.load(args.plan)
    photos = PhotoPlan.from_plan(plan)
    config = load_rig(args.rig)
    seen_by = config.binning(plan)
    pixels = what_pixels_see(
        config.geometry.bench(), corpus.grid, photos.angles_deg, options=seen_by
    )
    pairs = zip(args.smooth.split(","), args.pull.split(","), strict=True)
    strengths = [(float(s), float(p)) for s, p in pairs]
    variants = {
        "before": {"peak_theta_h_deg": 0.0, "peak_correction": False, "gap_windows": 0.0},
        "own-fits": {"peak_correction": False, "gap_windows": 0.0},
        **{
            f"corrected {s:g}/{p:g}": {"peak_correction": True, "gap_windows": 0.0}
            for s, p in strengths
        },
        **{f"gap {g:g}": {"gap_windows": g} for g in map(float, filter(None, args.gap.split(",")))},
    }
    cw = metrics.cosine_weights(corpus.grid)

    def score(est, truth) -> float:
        e = np.nan_to_num((est.values - truth.values) * cw, nan=0.0)
        t = np.nan_to_num(truth.values * cw, nan=0.0)
        return 100 * math.sqrt(float(np.sum(e**2) / np.sum(t**2)))

    names = sorted(corpus.names)
    picked = names[args.first :: args.every]
    print(f"{'material':26s} " + " ".join(f"{v:>18s}" for v in variants), flush=True)
    table = []
    defaults = dict(footprint_fit.correct_peak.__kwdefaults__)
    for name in picked:
        m = corpus.names.index(name)
        truth = corpus.brdf(m)
        measured, counts = photo_ideal.ideal(
            truth, photos, noise=args.noise, rng=np.random.default_rng(0), **pixels
        )
        others = _Others(corpus, m)
        row = []
        for label, kw in variants.items():
            if label.startswith("corrected"):
                s, p = (float(x) for x in label.split()[1].split("/"))
                footprint_fit.correct_peak.__kwdefaults__.update(smooth=s, pull=p)
            est = reconstruct(
                "footprint-fit", measured, plan=photos.to_plan(), corpus=others,
                counts=counts, **pixels, **kw,
            )  # fmt: skip
            footprint_fit.correct_peak.__kwdefaults__.update(defaults)
            row.append(score(est, truth))
        table.append(row)
        print(f"{name:26s} " + " ".join(f"{x:17.2f}%" for x in row), flush=True)
    a = np.array(table)
    print(f"{'median':26s} " + " ".join(f"{x:17.2f}%" for x in np.median(a, axis=0)))
    print(f"{'mean':26s} " + " ".join(f"{x:17.2f}%" for x in np.mean(a, axis=0)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
