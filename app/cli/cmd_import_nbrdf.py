"""``brdflab import-nbrdf ZIP|H5 [--name N] --out DIR|F``: Neural-BRDF networks to MERL files.

The networks are evaluated with numpy at the grid's lower-edge positions (``core.materials.nbrdf``),
the positions the fitting code gave the MERL values; bins with a direction below the horizon are
written as unmeasured (−1).
"""

from __future__ import annotations

import time
import zipfile
from pathlib import Path

from core import merl
from core.errors import ConfigError
from core.grid import TABULATION, parse_grid
from core.materials import nbrdf
from core.materials.corpus import split_names


def register(sub):
    p = sub.add_parser(
        "import-nbrdf",
        help="Neural-BRDF networks (zip or .h5) to MERL .binary files",
        description=__doc__.splitlines()[0].split(": ", 1)[1],
    )
    p.add_argument("source", metavar="ZIP|H5", help="Neural-BRDF zip (merl_nbrdf.zip) or one .h5")
    p.add_argument(
        "--name",
        action="append",
        metavar="N",
        help="material(s) to import from a zip, comma-separated or repeated (default: all)",
    )
    p.add_argument(
        "--out",
        metavar="DIR|F",
        help="folder for a zip's materials (created if missing); the file for one .h5 "
        "or a *.binary name",
    )
    p.add_argument("--grid", default="90x90x180", help="table size N_THxN_TDxN_PD (default MERL's)")
    p.add_argument("--list", action="store_true", help="list the materials and write nothing")
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    source = Path(args.source)
    available = nbrdf.list_materials(source)  # FormatError for anything but a zip or .h5
    names = split_names(args.name) or None
    if names is not None:
        nbrdf.check_names(names, available, source=str(source))
    if args.list:
        for n in available:
            out.say(n)
        return {"source": str(source), "count": len(available), "names": available}
    if not args.out:
        raise ConfigError("import-nbrdf: --out DIR|F is required (or --list)")
    grid = parse_grid(args.grid)
    selected = names or available
    targets = _targets(source, Path(args.out), selected)

    started = time.monotonic()
    files = []
    for i, net in enumerate(nbrdf.iter_networks(source, selected)):
        path = merl.save(nbrdf.decode(net, grid), targets[net.name])
        files.append({"name": net.name, "file": str(path)})
        out.progress(i + 1, len(selected), "import-nbrdf", started=started)
    seconds = time.monotonic() - started
    where = files[0]["file"] if len(files) == 1 else str(Path(args.out))
    out.say(
        f"wrote {len(files)} MERL file{'s' * (len(files) != 1)} to {where} "
        f"({grid}, {TABULATION} tabulation) in {seconds:.1f} s"
    )
    return {
        "source": str(source),
        "out": str(Path(args.out)),
        "grid": list(grid.shape),
        "tabulation": TABULATION,
        "count": len(files),
        "files": files,
        "seconds": round(seconds, 3),
    }


def _targets(source: Path, out: Path, names: list[str]) -> dict[str, Path]:
    """Output path of each material: ``OUT`` itself for a ``.h5`` or a ``.binary`` name (one
    material), else ``OUT/<name>.binary`` in a folder (created if missing)."""
    single_h5 = not zipfile.is_zipfile(source)
    as_file = (single_h5 or out.suffix.lower() == ".binary") and not out.is_dir()
    if as_file:
        if len(names) != 1:
            raise ConfigError(
                f"--out {out}: a file name, but {source} holds {len(names)} materials; "
                "give a folder or one --name"
            )
        if not out.parent.is_dir():
            raise ConfigError(f"--out {out}: folder {out.parent} does not exist")
        return {names[0]: out}
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a folder (MERL files end in .binary)")
    out.mkdir(parents=True, exist_ok=True)
    return {n: out / f"{n}.binary" for n in names}
