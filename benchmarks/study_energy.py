"""Where the error metrics look: the share of ‖f‖² (and of ‖f·cos θi·cos θo‖²) per region.

The relative RMS of a table is a sum over bins of squared errors, so it weighs each region by
its share of ‖f‖². On MERL tables most of that share sits in a sliver of the table, at small
θh and grazing θd, where cos θi·cos θo is small: that is what a few-sample fit must get right
to score well in relative RMS, and what the cosine-weighted RMS discounts. Prints, for the
paper's four test materials, the share of each metric's weight in a few (θh, θd) regions and
the fraction of valid bins they hold. Index ranges are bins of the MERL grid (θh bin i starts
at (i/90)²·90°, θd bin j at j°).

    .venv/bin/python benchmarks/study_energy.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import metrics
from core.grid import Grid
from core.materials import corpus as corpus_mod
from core.materials import nbrdf

TESTS = ("dark-red-paint", "gold-paint", "specular-orange-phenolic", "alum-bronze")
#: (label, θh bins, θd bins)
REGIONS = (
    ("θh < 4.4°, θd ≥ 80°", slice(0, 20), slice(80, 90)),
    ("θh < 17.8°, θd ≥ 70°", slice(0, 40), slice(70, 90)),
    ("θd ≥ 85°", slice(0, 90), slice(85, 90)),
    ("θh < 1.1°", slice(0, 10), slice(0, 90)),
)


def shares(values: np.ndarray, grid: Grid) -> dict[str, tuple[float, float]]:
    """Per region: (share of ‖f‖², share of ‖f·c‖²) over the valid bins."""
    valid = grid.valid
    f = np.where(valid, np.nan_to_num(values), 0.0)
    c = metrics.cosine_weights(grid)
    e = (f**2).sum(axis=0)
    ec = ((f * c) ** 2).sum(axis=0)
    return {
        label: (float(e[h, d].sum() / e.sum()), float(ec[h, d].sum() / ec.sum()))
        for label, h, d in REGIONS
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--zip", default=str(corpus_mod.SHARED_NBRDF_ZIP))
    args = ap.parse_args(argv)
    grid = Grid()
    valid = grid.valid
    print(f"{'region':24s} {'bins':>6s}  " + "  ".join(f"{n[:14]:>14s}" for n in TESTS))
    rows = {n: shares(nbrdf.decode(nbrdf.load_network(args.zip, n)).values, grid) for n in TESTS}
    for label, h, d in REGIONS:
        frac = valid[h, d].sum() / valid.sum()
        cells = "  ".join(f"{rows[n][label][0]:6.1%} /{rows[n][label][1]:6.1%}" for n in TESTS)
        print(f"{label:24s} {frac:6.1%}  {cells}")
    print("cells: share of ‖f‖² (relative RMS) / share of ‖f·cos θi·cos θo‖² (cosine-weighted)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
