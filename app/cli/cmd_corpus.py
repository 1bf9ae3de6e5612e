"""``brdflab corpus build|info``: the database of tabulated BRDFs the analysis learns from.

``corpus build [--source synthetic|merl:DIR|nbrdf:ZIP] [--exclude N,...] [--grid 90x90x180]
--out DIR`` tabulates every material of the source into a corpus folder (float32, memory-mapped
when loaded). Without ``--source`` it uses the shared Neural-BRDF zip beside the checkout when
there is one, else the embedded synthetic set of analytic materials. ``corpus info DIR``
describes a corpus.
"""

from __future__ import annotations

import argparse
import time

from core.errors import ConfigError
from core.grid import parse_grid
from core.materials import corpus


def register(sub):
    p = sub.add_parser(
        "corpus",
        help="build or describe a corpus of tabulated BRDFs",
        description="Build or describe a corpus of tabulated BRDFs.",
    )
    nested = p.add_subparsers(
        dest="corpus_command", parser_class=type(p), metavar="SUBCOMMAND", required=True
    )

    b = nested.add_parser(
        "build",
        help="tabulate a source's materials into a corpus folder",
        description="Tabulate every material of a source into a corpus folder.",
    )
    b.add_argument(
        "--source",
        help="synthetic[:N] | merl:DIR | nbrdf:ZIP (default: the shared Neural-BRDF zip if "
        "present, else synthetic)",
    )
    b.add_argument(
        "--exclude",
        action="append",
        metavar="N,...",
        help="material names to leave out, comma-separated or repeated",
    )
    b.add_argument(
        "--paper-holdout",
        action="store_true",
        help="also leave out the paper's test materials: " + ", ".join(corpus.PAPER_TEST_MATERIALS),
    )
    b.add_argument("--grid", default="90x90x180", help="table size N_THxN_TDxN_PD (default MERL's)")
    b.add_argument("--out", required=True, metavar="DIR", help="corpus folder (created if missing)")
    b.set_defaults(func=run_build)

    i = nested.add_parser("info", help="describe a corpus folder", description="Describe a corpus.")
    i.add_argument("dir", metavar="DIR", help="corpus folder")
    i.add_argument("--names", action="store_true", help="list every material name")
    i.set_defaults(func=run_info)

    for q in (b, i):  # also accepted after the subcommand; main.py adds it to "corpus"
        q.add_argument(
            "--json", action="store_true", default=argparse.SUPPRESS, help="machine-readable output"
        )
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    raise ConfigError("corpus: choose a subcommand, build or info")  # argparse requires one


def run_build(args, out) -> dict:
    source = args.source or corpus.default_source()
    exclude = corpus.split_names(args.exclude)
    if args.paper_holdout:
        exclude += [n for n in corpus.PAPER_TEST_MATERIALS if n not in exclude]
    grid = parse_grid(args.grid)
    started = time.monotonic()

    def progress(done: int, total: int, name: str) -> None:
        out.progress(done, total, "corpus build", started=started)

    c = corpus.build(source, args.out, exclude=exclude, grid=grid, progress=progress)
    seconds = time.monotonic() - started
    s = c.summary()
    s["seconds"] = round(seconds, 3)
    out.say(
        f"corpus {c.path}: {len(c)} materials from {c.source} on {c.grid} "
        f"({s['bytes'] / 2**20:.1f} MiB float32) in {seconds:.1f} s"
    )
    if c.excluded:
        out.say(f"  excluded    {', '.join(c.excluded)}")
    return s


def run_info(args, out) -> dict:
    c = corpus.load(args.dir)
    s = c.summary()
    out.say(f"{c.path}: corpus of {len(c)} materials")
    out.say(f"  grid        {c.grid} ({c.grid.size:,} bins, {int(c.valid.sum()):,} valid)")
    out.say(f"  source      {c.source}")
    out.say(f"  excluded    {', '.join(c.excluded) or '-'}")
    out.say(f"  values      {s['bytes'] / 2**20:.1f} MiB {s['dtype']}, {s['tabulation']} positions")
    out.say(f"  created     {s['created']}")
    out.say(f"  sha256      {c.identity}")
    if args.names:
        for n in c.names:
            out.say(f"  {n}")
    else:
        shown = ", ".join(c.names[:6]) + (", ..." if len(c) > 6 else "")
        out.say(f"  names       {shown}")
    return s
