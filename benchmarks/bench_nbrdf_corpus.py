"""Neural-BRDF decode throughput and the cost of building the paper's 96-material corpus.

Run: ``.venv/bin/python benchmarks/bench_nbrdf_corpus.py``; needs ``../shared/data/merl_nbrdf.zip``.
Prints numbers; asserts nothing. The corpus build runs in a fresh child process so that its
peak resident memory is its own (``VmHWM`` of ``/proc/self/status``, which counts mapped file
pages too; ``ru_maxrss`` would not do, Linux carries the parent's peak into a child across
``exec``); the baseline is a child that only imports the modules. Writes ~1.7 GB into a
temporary folder.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from core.grid import MERL_GRID
from core.materials import corpus, nbrdf

ZIP = corpus.SHARED_NBRDF_ZIP


def _peak_rss_kib() -> int:
    """This process's peak resident set (KiB): VmHWM, else ru_maxrss where /proc is missing."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _child(mode: str, out: str) -> None:
    """Runs in the child: ``import`` (baseline) or ``build`` into ``out``; prints JSON."""
    result: dict = {}
    if mode == "build":
        tracemalloc.start()
        t = time.perf_counter()
        c = corpus.build(f"nbrdf:{ZIP}", out, exclude=corpus.PAPER_TEST_MATERIALS)
        result["seconds"] = time.perf_counter() - t
        result["python_peak_bytes"] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        result["materials"] = len(c)
        result["build_maxrss_kib"] = _peak_rss_kib()
        result["bytes"] = int(c.values.nbytes)
        del c
        t = time.perf_counter()
        c = corpus.load(out)
        result["load_seconds"] = time.perf_counter() - t
        t = time.perf_counter()
        m = c.matrix(0)
        result["matrix_seconds"] = time.perf_counter() - t
        result["matrix_shape"] = list(m.shape)
    result["maxrss_kib"] = _peak_rss_kib()
    print(json.dumps(result))


def _run_child(mode: str, out: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.run(
        [sys.executable, __file__, "--child", mode, out],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    if not ZIP.is_file():
        print(f"shared data missing: {ZIP}")
        return
    # The corpus first, in children started while this process is still small.
    per_material = 3 * MERL_GRID.size * 4
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_TMP")) as tmp:
        base = _run_child("import", tmp)
        r = _run_child("build", str(Path(tmp) / "corpus"))
    t = time.perf_counter()
    nets = list(nbrdf.iter_networks(ZIP))
    t_read = time.perf_counter() - t
    print(f"Neural-BRDF zip: {len(nets)} networks read in {t_read * 1e3:.0f} ms")

    out32 = np.empty((3, *MERL_GRID.shape), dtype=np.float32)
    nbrdf.decode_values(nets[0], out=out32)  # warm-up
    each = []
    for net in nets:
        t = time.perf_counter()
        nbrdf.decode_values(net, out=out32)
        each.append(time.perf_counter() - t)
    t_raw = sum(each)
    t = time.perf_counter()
    for net in nets:
        nbrdf.decode(net)
    t_dec = time.perf_counter() - t
    n = len(nets)
    print(f"decode at full resolution {MERL_GRID} ({int(MERL_GRID.valid.sum()):,} valid bins):")
    print(f"  decode_values -> float32     {t_raw:6.1f} s  {n / t_raw:5.2f} materials/s")
    print(f"  decode -> TabulatedBrdf f64  {t_dec:6.1f} s  {n / t_dec:5.2f} materials/s")
    print(
        f"  per material (float32): min {min(each):.3f} s, median {np.median(each):.3f} s, "
        f"max {max(each):.3f} s  (a spread means other load on the machine)"
    )

    rss = (r["build_maxrss_kib"] - base["maxrss_kib"]) * 1024
    print(f"corpus build, nbrdf source minus the paper's 4 test materials, {MERL_GRID}:")
    print(f"  {r['materials']} materials, {r['bytes'] / 1e9:.2f} GB float32 written")
    print(
        f"  build time        {r['seconds']:6.1f} s  "
        f"{r['materials'] / r['seconds']:5.2f} materials/s"
        f"  (includes SHA-256 and fsync)"
    )
    print(
        f"  peak RSS          {r['build_maxrss_kib'] / 1024:6.0f} MiB  (imports alone "
        f"{base['maxrss_kib'] / 1024:.0f} MiB, so +{rss / 2**20:.0f} MiB = "
        f"{rss / per_material:.1f} materials of {per_material / 2**20:.1f} MiB)"
    )
    print(f"  Python peak heap  {r['python_peak_bytes'] / 2**20:6.0f} MiB  (tracemalloc)")
    print(f"  load (memmap)     {r['load_seconds'] * 1e3:6.1f} ms")
    print(
        f"  matrix(0) {tuple(r['matrix_shape'])}  {r['matrix_seconds']:6.2f} s  "
        f"(peak RSS then {r['maxrss_kib'] / 1024:.0f} MiB: the matrix and the mapped pages read)"
    )


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        _child(sys.argv[2], sys.argv[3])
    else:
        main()
