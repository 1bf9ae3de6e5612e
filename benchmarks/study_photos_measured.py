"""Photo plans measured end to end on a simulated rig, beside their ideal, through the CLI.

For each photo plan and each material: ``brdflab scan`` (the simulated camera renders the
material, raws through rawpy, HDR, every bin of every photo), ``brdflab reconstruct`` (the
plan's method), ``brdflab evaluate`` (the ideal: the truth sampled as the plan's photos see
it), and ``brdflab compare`` of both against the truth, in the three metrics and below the
grazing limit. Prints a table; asserts nothing.

Run::

    .venv/bin/python benchmarks/study_photos_measured.py --plans P --corpus C \\
        [--rig sim] [--materials gold-paint,...] [--photos 3,20] [--work DIR]

``P`` holds ``photos-K.npz`` (``brdflab analyze --corpus C --out P --rig sim --photos 3,20``),
``C`` the corpus they were made from (the paper's four materials held out). The truths are the
shared Neural-BRDF networks decoded at MERL resolution (``brdflab import-nbrdf``). One rig
calibration is made first and reused by every scan (``--calibration``), as a lab would.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BRDFLAB = str(ROOT / ".venv" / "bin" / "brdflab")
ZIP = ROOT.parent / "shared" / "data" / "merl_nbrdf.zip"
PAPER = "gold-paint,dark-red-paint,alum-bronze,specular-orange-phenolic"
GRAZING_DEG = 78.5


def brdflab(*args: str | Path) -> dict:
    """Run a brdflab command with --json; its result (stderr goes through)."""
    done = subprocess.run(
        [BRDFLAB, *map(str, args), "--json"], capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        sys.exit(f"brdflab {' '.join(map(str, args))} failed:\n{done.stderr.strip()}")
    return json.loads(done.stdout)


def scores(estimate: Path, truth: Path) -> dict[str, float]:
    """The three metrics over every bin, and the relative RMS below the grazing limit (%)."""
    every = brdflab("compare", estimate, truth)
    below = brdflab("compare", estimate, truth, "--max-theta-d", GRAZING_DEG)
    return {
        "cos": 100 * every["cosine_weighted_rms"],
        "rel": 100 * every["relative_rms"],
        "log": every["log_rmse"],
        "rel<78.5": 100 * below["relative_rms"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", required=True, type=Path)
    ap.add_argument("--corpus", required=True, type=Path)
    ap.add_argument("--rig", default="sim")
    ap.add_argument("--materials", default=PAPER)
    ap.add_argument("--photos", default="3,20")
    ap.add_argument("--work", type=Path, default=Path("/tmp/brdflab-photos-measured"))
    args = ap.parse_args(argv)
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    truths = {}
    for name in args.materials.split(","):
        truths[name] = work / f"{name}.binary"
        if not truths[name].is_file():
            brdflab("import-nbrdf", ZIP, "--name", name, "--out", truths[name])
    tag = Path(args.rig).stem  # a rig's name, or its file's (--rig lab.toml)
    cal = work / f"calibration-{tag}.json"
    if not cal.is_file():
        brdflab("calibrate", "--rig", args.rig, "--instant", "--out", cal, "--work", work / "cal")
    rows = []
    for k in args.photos.split(","):
        plan = args.plans / f"photos-{k}.npz"
        for name, truth in truths.items():
            session = work / f"s-{tag}-{k}-{name}"
            started = time.perf_counter()
            if not (session / "session.json").is_file():
                brdflab(
                    "scan", "--rig", args.rig, "--instant", "--plan", plan, "--session", session,
                    "--material", truth, "--calibration", cal,
                )  # fmt: skip
            scan_s = time.perf_counter() - started
            measured = work / f"m-{tag}-{k}-{name}.binary"
            made = brdflab(
                "reconstruct", session, "--corpus", args.corpus, "--out", measured
            )  # fmt: skip
            ideal = work / f"i-{tag}-{k}-{name}.binary"
            brdflab(
                "evaluate", "--truth", truth, "--plan", plan, "--rig", args.rig,
                "--corpus", args.corpus, "--out", ideal,
            )  # fmt: skip
            m, i = scores(measured, truth), scores(ideal, truth)
            size = sum(f.stat().st_size for f in session.rglob("*") if f.is_file())
            rows.append((k, name, made["method"], m, i, scan_s, size))
            print(
                f"photos-{k:>3} {name:26s} {made['method']:14s} measured cos {m['cos']:7.2f} % "
                f"rel {m['rel']:8.2f} % rel<78.5 {m['rel<78.5']:7.2f} % log {m['log']:.4f} | "
                f"ideal cos {i['cos']:7.2f} % rel<78.5 {i['rel<78.5']:7.2f} % | "
                f"scan {scan_s:6.1f} s, session {size / 1e6:7.1f} MB",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
