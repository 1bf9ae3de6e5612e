"""``brdflab export SOURCE --out DIR``: MERL file, EXR slices, PNG previews and a report.

SOURCE is a MERL ``.binary`` file or a session folder. From a session it exports the newest
reconstruction in ``reconstructions/`` (or the one ``--method`` names, as
``brdflab reconstruct`` stores it), or, when there is none, the measured bins (unmeasured
bins written as −1); the output says which. See :mod:`core.output.export` and docs/export.md.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from core import merl
from core.acquisition.session import Session, measured_table
from core.brdf import TabulatedBrdf
from core.errors import BrdflabError, ConfigError, FormatError
from core.jsonfile import read_json_object
from core.output import export
from core.reconstruction.reconstruct import METHODS, load_methods


def _phi_list(text: str) -> list[float]:
    try:
        return [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected degrees separated by commas (e.g. 0,45,90), got {text!r}"
        ) from None


def register(sub):
    load_methods()
    p = sub.add_parser(
        "export",
        help="MERL .binary, EXR slices, PNG previews and a one-page report",
        description="Export a MERL file or a session's table: STEM.binary, float32 EXR slices "
        "at the given phiD and the whole table as EXR, PNG previews (sphere, slice, polar) and "
        "STEM-report.html, one self-contained page.",
    )
    p.add_argument("source", metavar="SOURCE", help="MERL .binary file or session folder")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write (created)")
    p.add_argument(
        "--method",
        choices=sorted(METHODS),
        help="session: the reconstruction by this method (default: the newest one)",
    )
    p.add_argument("--reference", metavar="F.binary", help="known table: metrics in the report")
    p.add_argument("--name", metavar="STEM", help="base of the file names")
    p.add_argument(
        "--phi-d",
        type=_phi_list,
        default=list(export.DEFAULT_PHI_D_DEG),
        metavar="DEG,...",
        help="phiD of the EXR slices, degrees in [0, 180) (default 0,45,90,135)",
    )
    p.set_defaults(func=run)
    return p


def _slug(text: str) -> str:
    """A file-name stem: ``ggx(roughness=0.2)-cwb`` → ``ggx-roughness-0.2-cwb``."""
    safe = "".join(c if c.isalnum() or c in "_." else "-" for c in text)
    return "-".join(part for part in safe.split("-") if part).strip(".") or "brdf"


def session_table(session: Session, *, method: str | None = None) -> tuple[TabulatedBrdf, str]:
    """The table to export from a session, and what it is (``reconstruction M`` or ``measured``).

    The reconstruction ``method`` names, else the newest ``reconstructions/*.binary`` by
    modification time, else the measured bins.
    """
    folder = session.folder / "reconstructions"
    found = sorted(folder.glob("*.binary")) if folder.is_dir() else []
    material = str(session.info.get("material", {}).get("name") or session.folder.name)
    if method is not None:
        # reconstruction_path() would create a missing folder; exporting writes nothing there.
        path = session.reconstruction_path(method) if folder.is_dir() else folder / "-"
        if not path.is_file():
            have = ", ".join(p.stem for p in found) or "none"
            raise ConfigError(
                f"{session.folder}: no {method} reconstruction (reconstructions: {have}); "
                f"run brdflab reconstruct {session.folder} --method {method} first"
            )
    elif found:
        path = max(found, key=lambda p: (p.stat().st_mtime_ns, p.name))
    else:
        table = measured_table(session, name=material)
        if not table.measured().any():
            raise ConfigError(f"{session.folder}: no reconstruction and no measured bins yet")
        return dataclasses.replace(table, meta={**table.meta, "source": "measured bins"}), (
            "measured"
        )
    table = merl.load(path)
    # Keep the file body (byte-identical export); name it for the material, not the file.
    meta = {**table.meta, "method": path.stem, "session": str(session.folder)}
    made = export.provenance_path(path)
    if made.is_file():  # written by brdflab reconstruct: the plan and corpus it used
        try:
            info = read_json_object(made, what="a reconstruction's provenance")
        except FormatError as err:
            info = {"plan": f"unknown ({err})"}
        else:
            if info.get("sha256") != export.file_sha256(path):
                info = {}  # about an earlier file of that name
        meta.update({k: info[k] for k in ("plan", "corpus") if isinstance(info.get(k), str)})
    return dataclasses.replace(table, name=material, meta=meta), f"reconstruction {path.stem}"


def run(args, out) -> dict:
    source = Path(args.source)
    session = None
    if source.is_dir():
        session = Session.open(source)
        table, what = session_table(session, method=args.method)
        stem = args.name or _slug(f"{table.name}-{what.split()[-1]}")
    elif source.exists():
        if args.method is not None:
            raise ConfigError(f"--method applies to a session folder; {source} is a file")
        table, what = merl.load(source), "file"
        stem = args.name or _slug(source.stem)
    else:
        raise BrdflabError(f"{source}: no such file or folder")
    reference = merl.load(args.reference) if args.reference else None
    if what == "measured":
        out.say(f"{source}: no reconstruction in reconstructions/; exporting the measured bins")
    elif session is not None:
        out.say(f"{source}: exporting the {what} ({table.meta.get('source')})")
    else:
        out.say(f"{source}: exporting {table.grid} table {table.name}")
    files = export.export_all(
        table,
        args.out,
        stem=stem,
        session=session,
        reference=reference,
        phi_d_deg=args.phi_d,
    )
    for f in files:
        out.say(f"  {f}")
    return {
        "source": str(source),
        "table": what,
        "name": table.name,
        "stem": stem,
        "grid": list(table.grid.shape),
        "reference": args.reference,
        "files": [str(f) for f in files],
    }
