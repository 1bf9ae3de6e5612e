"""Export of a table: MERL ``.binary``, float32 OpenEXR slices, PNG previews, a one-page report.

Files :func:`export_all` writes into a folder, for a ``stem``:

- ``STEM.binary``: the table as a MERL file (:func:`core.merl.save`; a table loaded from a
  file is written back byte-identical);
- ``STEM-phidDDD.exr``, one per requested φd (:func:`exr_slices`): the θh × θd table at the φd
  bin holding that angle, and ``STEM-table.exr``, the whole table as one image;
- ``STEM-sphere.png``, ``STEM-slice.png``, ``STEM-polar.png``: the :mod:`core.output.preview` views;
- ``STEM-report.html`` (:func:`write_report`): one self-contained page (PNG and SVG inline,
  no scripts, no external files), laid out for one A4 sheet when printed.

EXR layout
----------
float32 R, G, B channels in BRDF units (1/sr), NaN where a bin holds no value (the in-memory
convention; MERL files store −1 there). Row ``i`` is θh bin ``i`` (row 0 at the top; θh in
its square-root index space, lower edge ``(i/n_θh)²·90°``), column ``j`` θd bin ``j`` (lower
edge ``j/n_θd·90°``). ``STEM-table.exr`` puts the φd bins side by side: column
``k·n_θd + j`` holds φd bin ``k``, θd bin ``j``. Each file's header attribute ``brdflab``
(:data:`core.acquisition.hdr.EXR_META_KEY`) holds JSON metadata: grid, φd bin and angles, units, the
tabulation positions, source and brdflab version (see :func:`exr_metadata`).

Every file is written atomically (:mod:`core.atomic`), and :func:`export_all` writes the whole
set into a hidden staging folder inside the target first, moving it in by renames only once
every file is written: a kill midway leaves earlier exports of the folder as they were and no
partial new set (at worst the hidden staging folder). Bad input is a one-line
:class:`core.errors.BrdflabError`.
"""

from __future__ import annotations

import base64
import datetime as _dt
import hashlib
import html
import math
import os
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from core import merl, metrics
from core.acquisition.hdr import write_exr
from core.acquisition.session import Session
from core.atomic import atomic_write, fsync_dir, staging_folder
from core.brdf import TabulatedBrdf
from core.errors import BrdflabError, ConfigError
from core.output import preview
from core.output.table_stats import summarize

#: φd of the default EXR slices, degrees.
DEFAULT_PHI_D_DEG = (0.0, 45.0, 90.0, 135.0)
#: ``kind`` of the EXR metadata: one θh × θd slice, or the whole table side by side.
KIND_SLICE = "brdflab-brdf-slice"
KIND_TABLE = "brdflab-brdf-table"
#: φd (degrees) of the slice preview and θi (degrees) of the polar plot in the report.
PREVIEW_PHI_D_DEG = 90.0
PREVIEW_THETA_I_DEG = 45.0
#: Colour of unmeasured bins in the slice preview: mid grey, unlike a black material.
#: θh ticks (degrees) of the slice plot; the axis is the table's square-root index space.
THETA_H_TICKS_DEG = (2, 10, 20, 45, 90)


def brdflab_version() -> str:
    """The installed brdflab version, or ``"unknown"`` when running from a bare checkout."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("brdflab")
    except PackageNotFoundError:
        return "unknown"


# -- checks -------------------------------------------------------------------------------------


def _check_table(table: TabulatedBrdf) -> None:
    if not isinstance(table, TabulatedBrdf):
        raise ConfigError(f"expected a TabulatedBrdf to export, got {type(table).__name__}")
    if not table.measured().any():
        raise BrdflabError(
            f"{table.name or 'table'}: no finite values in any bin; nothing to export"
        )


def _check_stem(stem: str) -> str:
    if not isinstance(stem, str) or not stem.strip():
        raise ConfigError("export needs a non-empty file name stem")
    if any(c in stem for c in "/\\\0") or stem.startswith(".") or stem != stem.strip():
        raise ConfigError(f"bad export name {stem!r}: no path separators, no leading dot or blanks")
    return stem


def _folder(folder: str | os.PathLike) -> Path:
    """The output folder, created if missing; a one-line error when that is impossible."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise BrdflabError(f"{folder}: exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BrdflabError(f"{folder}: cannot create the folder: {err.strerror or err}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise BrdflabError(f"{folder}: folder is not writable")
    return folder


def _session(session: Session | str | os.PathLike | None) -> Session | None:
    """A Session, opened (read only) when given as its folder."""
    if session is None or isinstance(session, Session):
        return session
    return Session.open(session)


def _phi_list(phi_d_deg: Sequence[float]) -> list[float]:
    try:
        phis = [float(p) for p in phi_d_deg]
    except (TypeError, ValueError):
        raise ConfigError(f"phi_d must be numbers in degrees, got {phi_d_deg!r}") from None
    if not phis:
        raise ConfigError("at least one phi_d is needed for the EXR slices")
    for p in phis:
        if not (math.isfinite(p) and 0.0 <= p < 180.0):
            raise ConfigError(f"phi_d must lie in [0, 180) degrees, got {p:g}")
    tags = [_phi_tag(p) for p in phis]
    if len(set(tags)) != len(tags):
        raise ConfigError(f"phi_d lists an angle twice: {', '.join(f'{p:g}' for p in phis)}")
    return phis


def _phi_tag(deg: float) -> str:
    """File-name tag of a φd, to 1/10000 degree: 45 → ``045``, 22.5 → ``022p5``."""
    whole, frac = f"{deg:.4f}".split(".")
    frac = frac.rstrip("0")
    return f"{int(whole):03d}p{frac}" if frac else f"{int(whole):03d}"


# -- EXR ----------------------------------------------------------------------------------------


def provenance_path(reconstruction: str | os.PathLike) -> Path:
    """Where ``brdflab reconstruct`` notes what made a reconstruction: beside it, ``.json``."""
    return Path(reconstruction).with_suffix(".json")


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _provenance(table: TabulatedBrdf) -> dict[str, Any]:
    """JSON-able provenance from the table's meta (only plain strings and numbers)."""
    keep = ("source", "session", "method", "plan", "corpus")
    out = {}
    for k in keep:
        v = table.meta.get(k)
        if isinstance(v, str) or (isinstance(v, int | float) and math.isfinite(v)):
            out[k] = v
    return out


def exr_metadata(table: TabulatedBrdf, *, kind: str, phi_d_bin: int | None = None) -> dict:
    """The JSON metadata of an exported EXR (see the module notes).

    Parameters
    ----------
    table : TabulatedBrdf
    kind : {KIND_SLICE, KIND_TABLE}, keyword-only
    phi_d_bin : int, keyword-only
        The φd bin of a slice.

    Returns
    -------
    dict
        ``kind``, ``name``, ``quantity``, ``units`` ("1/sr"), ``channels``, ``unmeasured``,
        ``grid`` [n_θh, n_θd, n_φd], ``tabulation``, ``rows``, ``columns``, ``theta_h_deg`` and
        ``theta_d_deg`` (tabulation positions, degrees), the φd bin fields, ``provenance``
        and ``brdflab`` (version).
    """
    g = table.grid
    th, td, pd = (np.degrees(a) for a in g.positions())
    meta: dict[str, Any] = {
        "kind": kind,
        "name": table.name,
        "quantity": "BRDF",
        "units": "1/sr",
        "channels": "R, G, B (float32)",
        "unmeasured": "NaN (MERL files store -1 there)",
        "grid": list(g.shape),
        "tabulation": "lower-edge",
        "rows": "theta_h bin i, row 0 at the top; lower edge (i/n_theta_h)^2 * 90 deg",
        "theta_h_deg": [round(float(v), 6) for v in th],
        "theta_d_deg": [round(float(v), 6) for v in td],
        "provenance": _provenance(table),
        "brdflab": brdflab_version(),
    }
    if kind == KIND_SLICE:
        if phi_d_bin is None:
            raise ValueError("a slice's metadata needs its phi_d bin")
        step = 180.0 / g.n_pd
        meta["columns"] = "theta_d bin j; lower edge j/n_theta_d * 90 deg"
        meta["phi_d_bin"] = int(phi_d_bin)
        meta["phi_d_bin_deg"] = [phi_d_bin * step, (phi_d_bin + 1) * step]
        meta["phi_d_position_deg"] = phi_d_bin * step
    else:
        meta["columns"] = "phi_d bin k, theta_d bin j at column k * n_theta_d + j"
        meta["phi_d_deg"] = [round(float(v), 6) for v in pd]
    return meta


def exr_slices(
    table: TabulatedBrdf,
    folder: str | os.PathLike,
    *,
    stem: str,
    phi_d_deg: Sequence[float] = DEFAULT_PHI_D_DEG,
    whole_table: bool = True,
) -> list[Path]:
    """Write θh × θd slices of ``table`` as float32 OpenEXR files.

    Parameters
    ----------
    table : TabulatedBrdf
        Values (3, n_θh, n_θd, n_φd) in 1/sr.
    folder : path-like
        Created if missing.
    stem : str, keyword-only
        Files are ``STEM-phidDDD.exr`` (``DDD`` the requested φd: 045, 022p5) and
        ``STEM-table.exr``.
    phi_d_deg : sequence of float, keyword-only
        φd of each slice, degrees in [0, 180); each slice is the φd bin holding that angle
        (its metadata states the bin and its range).
    whole_table : bool, keyword-only
        Also write ``STEM-table.exr``: all φd bins side by side, shape (n_θh, n_φd·n_θd).

    Returns
    -------
    list of Path
        The files written, slices in the order asked, then the whole table.

    Raises
    ------
    BrdflabError
        No finite value in the table, a bad stem or φd, a folder that cannot be written.
    """
    _check_table(table)
    stem = _check_stem(stem)
    phis = _phi_list(phi_d_deg)
    folder = _folder(folder)
    g = table.grid
    written = []
    for deg in phis:
        k = int(g.phi_d_index(np.radians(deg)))
        img = preview.slice_image(table, phi_d=np.radians(deg))  # (n_θh, n_θd, 3) float32
        meta = exr_metadata(table, kind=KIND_SLICE, phi_d_bin=k)
        meta["phi_d_deg"] = deg
        written.append(write_exr(folder / f"{stem}-phid{_phi_tag(deg)}.exr", img, meta=meta))
    if whole_table:
        # (3, θh, θd, φd) → (θh, φd, θd, 3) → (θh, φd·θd, 3): block k is φd bin k.
        img = np.transpose(table.values, (1, 3, 2, 0)).reshape(g.n_th, g.n_pd * g.n_td, 3)
        meta = exr_metadata(table, kind=KIND_TABLE)
        written.append(write_exr(folder / f"{stem}-table.exr", img, meta=meta))
    return written


# -- previews -----------------------------------------------------------------------------------


def _is_partial(table: TabulatedBrdf) -> bool:
    return not bool(table.measured()[table.grid.valid].all())


def preview_images(table: TabulatedBrdf) -> dict[str, np.ndarray]:
    """The three previews as sRGB uint8 images, keyed ``sphere``, ``slice``, ``polar``.

    A partial table (measured bins only) renders its sphere with nearest-bin lookups:
    trilinear ones would spread every hole over its eight neighbours. The slice (at
    :data:`PREVIEW_PHI_D_DEG`) is log-compressed, one bin a block of whole pixels, unmeasured
    bins grey (:data:`core.output.preview.UNMEASURED_RGB`).

    Returns
    -------
    dict of str → ndarray (H, W, 3) uint8
    """
    interpolation = "nearest" if _is_partial(table) else "trilinear"
    sphere = preview.to_srgb8(preview.sphere(table, size=256, interpolation=interpolation))
    slice8 = preview.slice_rgb8(table, phi_d=np.radians(PREVIEW_PHI_D_DEG))
    k = max(1, 256 // max(slice8.shape[:2]))
    slice8 = np.repeat(np.repeat(slice8, k, axis=0), k, axis=1)
    polar = preview.polar(
        table, theta_i=np.radians(PREVIEW_THETA_I_DEG), size=560, interpolation=interpolation
    ).image
    return {"sphere": sphere, "slice": slice8, "polar": polar}


def _png_base64(img8: np.ndarray) -> str:
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img8[..., ::-1]))  # RGB → BGR
    if not ok:
        raise BrdflabError("PNG encoding of a report image failed")
    return base64.b64encode(buf.tobytes()).decode("ascii")


# -- the report ---------------------------------------------------------------------------------

_CSS = """
@page { size: A4 portrait; margin: 10mm; }
* { box-sizing: border-box; }
body { font: 8pt/1.25 "DejaVu Sans", Helvetica, Arial, sans-serif; color: #222;
       margin: 0 auto; max-width: 190mm; }
h1 { font-size: 14pt; margin: 0 0 1mm; }
h2 { font-size: 9pt; margin: 2mm 0 0.8mm; border-bottom: 0.3mm solid #999; }
.sub { color: #555; margin-bottom: 2mm; }
.cols { display: flex; gap: 5mm; }
.col { flex: 1 1 0; min-width: 0; }
table { border-collapse: collapse; width: 100%; table-layout: fixed; }
td, th { padding: 0.3mm 1.2mm; vertical-align: top; text-align: left;
         overflow-wrap: anywhere; }
tr:nth-child(even) td { background: #f3f3f3; }
th { font-weight: 600; background: #e6e6e6; }
td.k { color: #555; width: 40%; }
td.n, th.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
.imgs { display: flex; gap: 3mm; align-items: flex-start; margin: 1mm 0 1mm; }
figure { margin: 0; }
.imgs figure.sphere { flex: 26 1 0; }
.imgs figure.slice { flex: 30 1 0; }
.imgs figure.polar { flex: 44 1 0; }
figure img, figure svg { width: 100%; height: auto; display: block; }
figure.hist svg { width: 70%; margin: 0 auto; }
table.metrics { table-layout: auto; }
figcaption { color: #555; font-size: 7.5pt; }
.note { color: #666; font-size: 7.5pt; }
footer { margin-top: 3mm; color: #777; font-size: 7pt; }
@media print { body { max-width: none; } }
"""


def _fmt(v: Any, *, digits: int = 4) -> str:
    """A value for a table cell: numbers to ``digits`` significant digits, lists joined."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | np.integer):
        return f"{int(v):,}"
    if isinstance(v, float | np.floating):
        return f"{float(v):.{digits}g}" if math.isfinite(v) else str(float(v))
    if isinstance(v, list | tuple | np.ndarray):
        items = list(np.asarray(v, dtype=object).ravel()) if isinstance(v, np.ndarray) else v
        text = ", ".join(_fmt(x, digits=digits) for x in items[:12])
        return f"[{text}{', …' if len(items) > 12 else ''}]"
    if isinstance(v, Mapping):
        return "; ".join(f"{k}: {_fmt(x, digits=digits)}" for k, x in v.items())
    return str(v)


def _rows(rows: Sequence[tuple[str, Any]]) -> str:
    cells = "".join(
        f'<tr><td class="k">{html.escape(k)}</td><td>{html.escape(_fmt(v))}</td></tr>'
        for k, v in rows
    )
    return f"<table>{cells}</table>"


def _flatten(data: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Leaves of nested dicts as ("a · b", value); lists stay leaves."""
    if isinstance(data, Mapping):
        for k, v in data.items():
            yield from _flatten(v, f"{prefix} · {k}" if prefix else str(k))
    else:
        yield prefix or "value", data


def _stats_section(table: TabulatedBrdf) -> str:
    s = summarize(table)
    rows: list[tuple[str, Any]] = [
        ("dims", " × ".join(map(str, s["dims"])) + f" ({s['bins']:,} bins per channel)"),
        ("valid bins", f"{s['valid_bins']:,} (both directions above the horizon)"),
        ("measured", f"{s['measured_bins']:,} bins, {s['measured_valid_bins']:,} of them valid"),
    ]
    if s["mean"] is not None:
        for key in ("min", "max", "mean"):
            rows.append((f"{key} (RGB), 1/sr", s[key]))
    prov = _provenance(table)
    rows += list(prov.items())
    return "<h2>Table</h2>" + _rows(rows)


def _metrics_section(table: TabulatedBrdf, reference: TabulatedBrdf) -> str:
    try:
        m = metrics.compare(table, reference)
    except ConfigError as err:  # e.g. no bin measured in both: the rest of the page still helps
        return f'<h2>Against the reference</h2><p class="note">{html.escape(str(err))}</p>'
    head = '<tr><th>metric</th><th class="n">all</th>' + "".join(
        f'<th class="n">{c}</th>' for c in "RGB"
    )
    body = []
    for key, label, pct in (
        ("relative_rms", "relative RMS", True),
        ("cosine_weighted_rms", "cosine-weighted RMS", True),
        ("log_rmse", "log RMSE", False),
    ):
        vals = [m[key], *m["per_channel"][key]]
        cells = "".join(
            f'<td class="n">{100 * v:.2f} %</td>' if pct else f'<td class="n">{v:.4g}</td>'
            for v in vals
        )
        body.append(f"<tr><td>{label}</td>{cells}</tr>")
    note = (
        f'<p class="note">Against {html.escape(reference.name or "the reference")} on '
        f"{m['bins']:,} bins valid and measured in both (docs/metrics.md).</p>"
    )
    rows = f"<table class='metrics'>{head}</tr>{''.join(body)}</table>"
    return f"<h2>Against the reference</h2>{rows}{note}"


def _session_section(session: Session) -> str:
    info = session.info
    material = info.get("material") if isinstance(info.get("material"), Mapping) else {}
    rig = info.get("rig") if isinstance(info.get("rig"), Mapping) else {}
    angles = info.get("angles_deg") or []
    try:
        done = f"{len(session.finished())} of {len(angles)} done"
    except BrdflabError as err:
        done = f"journal unreadable: {err}"
    try:
        plan = session.plan
        plan_text = f"{plan.name} ({plan.method}), {plan.bins.size:,} bins on {plan.grid}"
    except BrdflabError as err:
        plan_text = f"unreadable: {err}"
    exposures = info.get("exposures_s") or []
    rows: list[tuple[str, Any]] = [
        ("session", session.folder.name),
        ("material", material.get("name")),
        ("created", info.get("created")),
        ("rig", " — ".join(str(x) for x in (rig.get("name"), rig.get("description")) if x) or None),
        ("plan", plan_text),
        ("arm angles", done),
        ("exposures", ", ".join(f"{_fmt(t)} s" for t in exposures)),
        ("state", info.get("state")),
    ]
    notes = {k: v for k, v in material.items() if k != "name"}
    if notes:
        rows.append(("material notes", notes))
    return "<h2>Session</h2>" + _rows(rows)


def _calibration_sections(session: Session) -> tuple[str, str]:
    """The calibration's values and, apart, its residuals (empty when there are none)."""
    cal = session.info.get("calibration")
    if not isinstance(cal, Mapping) or not cal:
        return '<h2>Calibration</h2><p class="note">No calibration stored in the session.</p>', ""
    # Whatever form is stored (radiometry only, or the rig's sphere, arm and radiometry),
    # show each leaf; the residuals get a section of their own.
    values = [(k, v) for k, v in _flatten({k: v for k, v in cal.items() if k != "residuals"})]
    values = [(k, v) for k, v in values if k != "schema"]
    residuals = cal.get("residuals")
    extra = ""
    if isinstance(residuals, Mapping) and residuals:
        extra = "<h2>Calibration residuals</h2>" + _rows(list(_flatten(residuals)))
    return "<h2>Calibration</h2>" + _rows(values), extra


def _coverage(session: Session, table: TabulatedBrdf) -> tuple[str, str]:
    """The coverage rows and the samples-per-bin histogram (SVG) of the session's plan."""
    try:
        plan = session.plan
        samples = session.all_samples()
    except BrdflabError as err:
        return f'<p class="note">Coverage unavailable: {html.escape(str(err))}</p>', ""
    grid = session.grid
    counts = np.bincount(samples.bins, minlength=grid.size)[: grid.size]
    planned = np.unique(plan.bins)
    per_bin = counts[planned]
    covered = int(np.count_nonzero(per_bin))
    outside = int(np.count_nonzero(counts)) - covered
    rows: list[tuple[str, Any]] = [
        ("measured / planned bins", f"{covered:,} / {planned.size:,}"),
        ("measured, not planned", outside),
        ("samples (pixels)", int(samples.bins.size)),
        (
            "samples per bin",
            f"median {float(np.median(per_bin)):g}, min {int(per_bin.min())}, "
            f"max {int(per_bin.max())}"
            if per_bin.size
            else "—",
        ),
    ]
    if table.grid == grid:
        in_table = int(np.count_nonzero(table.measured().ravel()[planned]))
        rows.append(("with a value here", f"{in_table:,} planned bins"))
    return _rows(rows), _histogram_svg(per_bin)


def _histogram_svg(per_bin: np.ndarray) -> str:
    """Bars of the number of planned bins by samples per bin: 0, 1, 2–3, 4–7, …"""
    if per_bin.size == 0:
        return ""
    top = int(per_bin.max())
    n_classes = 2 + (max(top, 1).bit_length() - 1)  # 0, then [2^k, 2^(k+1)) for k ≥ 0
    cls = np.where(per_bin == 0, 0, 1 + np.floor(np.log2(np.maximum(per_bin, 1))).astype(int))
    heights = np.bincount(cls, minlength=n_classes)
    labels = ["0"] + [
        str(2**k) if 2**k == 2 ** (k + 1) - 1 else f"{2**k}–{2 ** (k + 1) - 1}"
        for k in range(n_classes - 1)
    ]
    w, h, left, bottom, top_pad = 300.0, 120.0, 34.0, 30.0, 8.0
    bw = (w - left - 4) / n_classes
    peak = max(int(heights.max()), 1)
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w:g} {h:g}" '
        'font-family="DejaVu Sans, Arial, sans-serif" font-size="7">',
        f'<line x1="{left}" y1="{h - bottom}" x2="{w - 4}" y2="{h - bottom}" stroke="#444"/>',
        f'<text x="{left - 3}" y="{top_pad + 3}" text-anchor="end">{peak:,}</text>',
        f'<text x="{left - 3}" y="{h - bottom}" text-anchor="end">0</text>',
    ]
    for i, (count, label) in enumerate(zip(heights, labels, strict=True)):
        x = left + i * bw
        bar = (h - bottom - top_pad) * count / peak
        colour = "#c44" if i == 0 else "#4a7ab5"
        parts.append(
            f'<rect x="{x + 1:.1f}" y="{h - bottom - bar:.1f}" width="{bw - 2:.1f}" '
            f'height="{bar:.1f}" fill="{colour}"><title>{label}: {count}</title></rect>'
        )
        parts.append(
            f'<text x="{x + bw / 2:.1f}" y="{h - bottom + 9}" text-anchor="middle" '
            f'font-size="{6 if n_classes > 9 else 7}">{label}</text>'
        )
    parts.append(
        f'<text x="{(left + w) / 2:.1f}" y="{h - 6}" text-anchor="middle">'
        "samples per planned bin (bars: planned bins)</text></svg>"
    )
    return "".join(parts)


def _slice_svg(png_b64: str) -> str:
    """The slice PNG with axes: θd across (degrees), θh down in its square-root index space."""
    left, bottom, size = 30.0, 22.0, 200.0
    w, h = left + size + 6, size + bottom + 4
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w:g} {h:g}" '
        'font-family="DejaVu Sans, Arial, sans-serif" font-size="8">',
        f'<image x="{left}" y="0" width="{size}" height="{size}" preserveAspectRatio="none" '
        f'style="image-rendering: pixelated" href="data:image/png;base64,{png_b64}"/>',
        f'<rect x="{left}" y="0" width="{size}" height="{size}" fill="none" stroke="#444"/>',
    ]
    for deg in (0, 30, 60, 90):
        x = left + size * deg / 90
        parts.append(f'<text x="{x:.1f}" y="{size + 9}" text-anchor="middle">{deg}°</text>')
    parts.append(f'<text x="{left + size / 2}" y="{size + 19}" text-anchor="middle">θd</text>')
    for deg in THETA_H_TICKS_DEG:
        y = size * math.sqrt(deg / 90)
        parts.append(
            f'<text x="{left - 3}" y="{min(y, size) + 3:.1f}" text-anchor="end">{deg}°</text>'
        )
    parts.append(
        f'<text x="6" y="{size / 2}" text-anchor="middle" '
        f'transform="rotate(-90 6 {size / 2})">θh</text></svg>'
    )
    return "".join(parts)


def report_html(
    table: TabulatedBrdf,
    *,
    session: Session | str | os.PathLike | None = None,
    reference: TabulatedBrdf | None = None,
    title: str | None = None,
    images: Mapping[str, np.ndarray] | None = None,
) -> str:
    """The report page as an HTML string (see :func:`write_report`).

    Parameters
    ----------
    images : mapping, keyword-only
        The previews from :func:`preview_images`, when the caller has them already.
    """
    _check_table(table)
    if reference is not None and reference.grid != table.grid:
        raise ConfigError(
            f"reference {reference.name or ''} is on a {reference.grid} grid, "
            f"the table on {table.grid}"
        )
    session = _session(session)
    images = dict(images) if images is not None else preview_images(table)
    png = {k: _png_base64(v) for k, v in images.items()}
    title = title or f"{table.name or 'BRDF'} — brdflab report"
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    what = table.meta.get("method")
    kind = f"reconstruction ({what})" if what else "table"
    if _is_partial(table):
        kind += ", partial: measured bins only" if not what else ", partial"

    previews = (
        "<div class='imgs'>"
        f'<figure class="sphere"><img alt="lit sphere" src="data:image/png;base64,{png["sphere"]}">'
        "<figcaption>Lit sphere, light 45° upper left, orthographic view</figcaption></figure>"
        "<figure class='slice'>"
        + _slice_svg(png["slice"])
        + f"<figcaption>θh × θd at φd = {PREVIEW_PHI_D_DEG:g}°, log scale; grey: no value"
        "</figcaption></figure>"
        f'<figure class="polar"><img alt="polar plot" src="data:image/png;base64,{png["polar"]}">'
        f"<figcaption>Plane of incidence, θi = {PREVIEW_THETA_I_DEG:g}°, log scale; "
        "R, G, B curves</figcaption></figure></div>"
    )
    left = [_stats_section(table)]
    right = []
    if reference is not None:
        right.append(_metrics_section(table, reference))
    if session is not None:
        left.append(_session_section(session))
        calibration, residuals = _calibration_sections(session)
        rows, svg = _coverage(session, table)
        right.append("<h2>Plan coverage</h2>" + rows)
        if svg:
            right.append(f"<figure class='hist'>{svg}</figure>")
        right.append(calibration)
        left.append(residuals)
    source = _provenance(table).get("source") or _provenance(table).get("session") or ""
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>"
        f"<div class='sub'>{html.escape(table.name or 'unnamed')}: {html.escape(kind)}, "
        f"grid {table.grid}{' — ' + html.escape(str(source)) if source else ''}</div>"
        f"{previews}<div class='cols'><div class='col'>{''.join(left)}</div>"
        f"<div class='col'>{''.join(right)}</div></div>"
        f"<footer>brdflab {html.escape(brdflab_version())}, {now}. BRDF values in 1/sr; "
        "bins tabulated at their lower edges (docs/conventions.md).</footer>"
        "</body></html>\n"
    )


def write_report(
    table: TabulatedBrdf,
    path: str | os.PathLike,
    *,
    session: Session | str | os.PathLike | None = None,
    reference: TabulatedBrdf | None = None,
    title: str | None = None,
    images: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Write a one-page, self-contained HTML report of ``table``.

    The page holds the table's statistics (as ``brdflab info``), the previews (PNG and SVG
    inline), the three metrics against ``reference`` when given, and for a session its
    identity, calibration (whatever form is stored, with residuals) and plan coverage with a
    samples-per-bin histogram. No scripts and no external files; it prints on one A4 page.

    Parameters
    ----------
    table : TabulatedBrdf
    path : path-like
        The ``.html`` file; its folder must exist.
    session : Session or path-like, keyword-only
        The session the table comes from (or its folder).
    reference : TabulatedBrdf, keyword-only
        A known table on the same grid, for :func:`core.metrics.compare`.
    title : str, keyword-only
        Default ``"NAME — brdflab report"``.
    images : mapping, keyword-only
        Previews already rendered by :func:`preview_images`.

    Returns
    -------
    Path

    Raises
    ------
    BrdflabError
        No finite value in the table, a reference on another grid, a folder that cannot be
        written.
    """
    text = report_html(table, session=session, reference=reference, title=title, images=images)
    return atomic_write(path, text.encode("utf-8"))


# -- everything ---------------------------------------------------------------------------------


def export_all(
    table: TabulatedBrdf,
    folder: str | os.PathLike,
    *,
    stem: str,
    session: Session | str | os.PathLike | None = None,
    reference: TabulatedBrdf | None = None,
    progress: Callable[[str], None] | None = None,
    phi_d_deg: Sequence[float] = DEFAULT_PHI_D_DEG,
    title: str | None = None,
) -> list[Path]:
    """Write the MERL file, the EXR slices, the PNG previews and the report (module notes).

    Parameters
    ----------
    table : TabulatedBrdf
    folder : path-like
        Created if missing.
    stem : str, keyword-only
        Base of every file name.
    session, reference, title : keyword-only
        See :func:`write_report`.
    progress : callable, keyword-only
        ``progress(message)`` before each step (e.g. a GUI status line; called on the
        caller's thread).
    phi_d_deg : sequence of float, keyword-only
        φd of the EXR slices, degrees.

    Returns
    -------
    list of Path
        ``STEM.binary``, the EXRs, ``STEM-sphere.png``, ``STEM-slice.png``, ``STEM-polar.png``
        and ``STEM-report.html``, in that order.

    Raises
    ------
    BrdflabError
        As :func:`exr_slices` and :func:`write_report`; checked before anything is written.
    """
    _check_table(table)
    stem = _check_stem(stem)
    _phi_list(phi_d_deg)
    if reference is not None and reference.grid != table.grid:
        raise ConfigError(
            f"reference {reference.name or ''} is on a {reference.grid} grid, "
            f"the table on {table.grid}"
        )
    session = _session(session)  # a folder that is not a session fails here, before writing
    folder = _folder(folder)
    say = progress or (lambda _message: None)
    staging = staging_folder(folder, f".{stem}.export-")
    try:
        say(f"writing {stem}.binary")
        written = [merl.save(table, staging / f"{stem}.binary")]
        say("writing the EXR slices")
        written += exr_slices(table, staging, stem=stem, phi_d_deg=phi_d_deg)
        say("rendering the previews")
        images = preview_images(table)
        for key in ("sphere", "slice", "polar"):
            written.append(preview.write_png(staging / f"{stem}-{key}.png", images[key]))
        say("writing the report")
        written.append(
            write_report(
                table,
                staging / f"{stem}-report.html",
                session=session,
                reference=reference,
                title=title,
                images=images,
            )
        )
        # Every file is complete: move the set in (renames within one folder).
        final = []
        for path in written:
            final.append(path.replace(folder / path.name))
        fsync_dir(folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    say(f"exported {len(final)} files to {folder}")
    return final
