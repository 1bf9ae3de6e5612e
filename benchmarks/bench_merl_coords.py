"""MERL load/save throughput beside a plain file copy, and coordinate conversion throughput.

Run: ``.venv/bin/python benchmarks/bench_merl_coords.py`` (or ``make bench``).
Prints numbers; asserts nothing.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
from timing import best_of

from core import merl
from core.brdf import TabulatedBrdf
from core.coords import from_half_diff, half_diff
from core.grid import MERL_GRID


def main() -> None:
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "a.binary"
        merl.save(TabulatedBrdf(rng.uniform(0, 1, (3, *MERL_GRID.shape))), src)
        size_mb = src.stat().st_size / 1e6
        t_copy = best_of(lambda: shutil.copyfile(src, Path(tmp) / "copy.binary"))
        t_load = best_of(lambda: merl.load(src))
        loaded = merl.load(src)
        t_save = best_of(lambda: merl.save(loaded, Path(tmp) / "b.binary"))
        fresh = loaded.with_values(loaded.values)
        t_save_new = best_of(lambda: merl.save(fresh, Path(tmp) / "c.binary"))
    print(f"MERL file {size_mb:.1f} MB")
    print(f"  plain copy     {t_copy * 1e3:7.1f} ms  {size_mb / t_copy:7.0f} MB/s")
    print(
        f"  load           {t_load * 1e3:7.1f} ms  {size_mb / t_load:7.0f} MB/s"
        f"  ({t_load / t_copy:.1f}x copy)"
    )
    print(
        f"  save (loaded)  {t_save * 1e3:7.1f} ms  {size_mb / t_save:7.0f} MB/s"
        f"  ({t_save / t_copy:.1f}x copy, includes fsync)"
    )
    print(
        f"  save (new)     {t_save_new * 1e3:7.1f} ms  {size_mb / t_save_new:7.0f} MB/s"
        f"  ({t_save_new / t_copy:.1f}x copy, includes fsync)"
    )

    n = 1_000_000
    th, td = rng.uniform(0, np.pi / 2, (2, n))
    pd, ph = rng.uniform(-np.pi, np.pi, (2, n))
    t_from = best_of(lambda: from_half_diff(th, td, pd, ph), 3)
    wi, wo = from_half_diff(th, td, pd, ph)
    t_to = best_of(lambda: half_diff(wi, wo), 3)
    t_idx = best_of(lambda: MERL_GRID.flat_index(*MERL_GRID.index(th, td, pd)), 3)
    print(f"coordinates, {n:,} direction pairs")
    print(f"  half_diff       {n / t_to / 1e6:6.2f} M pairs/s")
    print(f"  from_half_diff  {n / t_from / 1e6:6.2f} M pairs/s")
    print(f"  bin index       {n / t_idx / 1e6:6.2f} M triples/s")


if __name__ == "__main__":
    main()
