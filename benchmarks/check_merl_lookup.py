"""Lookups against MERL's reference reader on structured direction sets, and a Lambertian's reach.

Run: ``.venv/bin/python benchmarks/check_merl_lookup.py [--nbrdf ZIP] [--n N]`` (the zip
defaults to ``../shared/data`` beside the checkout, or ``$BRDFLAB_SHARED_DATA``).
Prints numbers; asserts nothing. It also runs against the code before issue 15 (no
``Grid.lookup_index``), for the numbers before the fix.

1. ``TabulatedBrdf.eval`` against ``tests/core/reference_reader.py`` (an operation-for-operation
   transcription of ``BRDFRead.cpp``, on the C library's trigonometry through ``math``). The
   reader takes angles (θi, φi, θo, φo); ``eval`` takes the vectors a caller builds from them,
   ``(sin θ cos φ, sin θ sin φ, cos θ)`` with numpy. Sets: uniformly random directions; in-plane
   pairs (φo = φi or φi + π); mirror pairs (θo = θi, φo = φi + π: θh = 0); whole-degree angles
   (every angle an integer number of degrees); see ``tests/core/lookup_sets.py``; and a whole
   lattice of whole degrees (θi, θo = 0..89°, φi = 0, φo every 5°). For each set
   and material: the share of pairs whose bin differs from the reader's (and, for comparison,
   the share with ``half_diff``'s numpy angles alone, without ``Grid.lookup_index``'s second
   look near bin edges), the share whose value differs, and the largest relative value
   difference. Materials: a sharp GGX (roughness 0.05) tabulated by ``core.tabulate``, and
   gold-paint decoded from the Neural-BRDF zip (when it is there).
2. A Lambertian (``brdflab synth lambert --param albedo=0.5``, through a MERL file) looked up at
   uniformly random direction pairs above the horizon: the share that reads missing (NaN), and
   the share that reads anything but albedo/π.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import merl
from core.brdf import TabulatedBrdf
from core.coords import half_diff
from core.materials import nbrdf
from core.materials.models import registry
from core.tabulate import tabulate
from tests.core.lookup_sets import angle_sets, numpy_vectors, reader_indices

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
ZIP = Path(os.environ.get("BRDFLAB_SHARED_DATA", SHARED)) / "merl_nbrdf.zip"


def compare(brdf: TabulatedBrdf, angles: np.ndarray, want: np.ndarray) -> tuple[float, ...]:
    """% bins differing (eval's lookup, and half_diff's angles alone with numpy's trigonometry),
    % values differing, largest relative value difference."""
    wi, wo = numpy_vectors(angles)
    g = brdf.grid
    th, _, td, pd = half_diff(wi, wo)
    plain = g.flat_index(*g.index(th, td, pd))
    # Before issue 15 eval looked up half_diff's bins directly: the script runs there too.
    got_idx = g.lookup_index(wi, wo) if hasattr(g, "lookup_index") else plain
    got = brdf.eval(wi, wo)
    ref_val = brdf.values.reshape(3, -1)[:, want].T
    same = (got == ref_val) | (np.isnan(got) & np.isnan(ref_val))
    differs = ~same.all(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(got - ref_val) / np.maximum(np.abs(ref_val), 1e-300)
    rel = np.where(same, 0.0, np.where(np.isnan(rel), np.inf, rel))
    return (
        100 * np.mean(got_idx != want),
        100 * np.mean(plain != want),
        100 * np.mean(differs),
        float(rel.max(initial=0.0)),
    )


def degree_lattice() -> np.ndarray:
    """The whole lattice θi, θo = 0..89°, φi = 0, φo = 0, 5, ..., 355° (583,200 pairs)."""
    ti, to, fo = np.meshgrid(np.arange(90), np.arange(90), np.arange(0, 360, 5), indexing="ij")
    zero = np.zeros(ti.size)
    return np.radians(np.stack([ti.ravel(), zero, to.ravel(), fo.ravel()], axis=1).astype(float))


def lookups(materials: dict[str, TabulatedBrdf], n: int) -> None:
    sets = angle_sets(np.random.default_rng(1), n)
    sets["degree-lattice"] = degree_lattice()
    print(f"1. eval against the reference reader ({n:,} pairs a set; the lattice 583,200)")
    print(
        f"   {'material':12s} {'set':14s} {'bins differ':>12s} {'(half_diff)':>12s}"
        f" {'values':>8s} {'max rel':>8s}"
    )
    for name, angles in sets.items():
        want = reader_indices(angles)
        for mat, brdf in materials.items():
            bins, plain, vals, rel = compare(brdf, angles, want)
            print(f"   {mat:12s} {name:14s} {bins:11.3f}% {plain:11.3f}% {vals:7.3f}% {rel:8.3g}")


def lambert_reach(n: int) -> None:
    albedo = 0.5
    brdf = tabulate(registry.make("lambert", albedo=albedo).eval)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "lambert.binary"
        merl.save(brdf, path)
        table = merl.load(path)
    rng = np.random.default_rng(2)
    wi, wo = rng.normal(size=(2, n, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    got = table.eval(wi[up], wo[up])
    missing = np.isnan(got).any(axis=1)
    wrong = ~(got == albedo / np.pi).all(axis=1)
    elev = np.degrees(np.arcsin(np.minimum(wi[up, 2], wo[up, 2])))
    far = float(elev[missing].max()) if missing.any() else 0.0
    zero_bins = int(np.count_nonzero((table.values == 0).any(axis=0)))
    print(f"2. synthesised Lambertian (albedo {albedo}) at {int(up.sum()):,} random valid pairs")
    print(
        f"   read missing       {100 * missing.mean():.4f} %  (within {far:.2f} deg of the horizon)"
    )
    print(f"   not albedo/pi      {100 * wrong.mean():.4f} %")
    print(f"   bins holding 0     {zero_bins}")
    print(f"   bins with a value  {int(table.measured().sum()):,}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nbrdf", type=Path, default=ZIP, help="Neural-BRDF zip (gold-paint)")
    parser.add_argument("--n", type=int, default=20_000, help="pairs per set (default %(default)s)")
    parser.add_argument("--reach-n", type=int, default=2_000_000, help="pairs for part 2")
    args = parser.parse_args()
    materials = {"ggx-0.05": tabulate(registry.make("ggx", roughness=0.05).eval, name="ggx")}
    if args.nbrdf.is_file():
        materials["gold-paint"] = nbrdf.decode(nbrdf.load_network(args.nbrdf, "gold-paint"))
    else:
        print(f"({args.nbrdf} not found: the analytic material only)")
    lookups(materials, args.n)
    lambert_reach(args.reach_n)


if __name__ == "__main__":
    main()
