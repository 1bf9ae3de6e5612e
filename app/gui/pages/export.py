"""Export: the reconstruction (or the measured bins) as MERL .binary, EXR slices, PNG previews
and a one-page report (:mod:`core.output.export`), into the session or anywhere."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QSplitter,
)

from core import merl
from core.acquisition.session import Session
from core.brdf import TabulatedBrdf
from core.output import export as core_export
from core.output import preview

from ..images import ImagePane, polar_rgb8, sphere_rgb8
from .base import Page

#: What the file list calls each kind of file.
KINDS = {
    ".binary": "MERL BRDF",
    ".exr": "EXR (float32, 1/sr)",
    ".png": "preview",
    ".html": "report",
}
PREVIEWS = ("sphere", "slice", "polar")

RECONSTRUCTION, MEASURED = "reconstruction", "measured bins (unmeasured written as −1)"


def export_binary(table: TabulatedBrdf, path: str | Path) -> list[Path]:
    return [merl.save(table, path)]


def export_previews(table: TabulatedBrdf, folder: str | Path, stem: str) -> list[Path]:
    """``{stem}-sphere.png``, ``-slice.png`` and ``-polar.png`` in ``folder`` (worker-safe)."""
    folder = Path(folder)
    partial = not bool(table.measured()[table.grid.valid].all())
    return [
        preview.write_png(
            folder / f"{stem}-sphere.png", sphere_rgb8(table, size=512, partial=partial)
        ),
        preview.write_png(folder / f"{stem}-slice.png", preview.slice_rgb8(table.values)),
        preview.write_png(folder / f"{stem}-polar.png", polar_rgb8(table, size=800)),
    ]


def read_previews(paths: list[Path]) -> dict[str, Any]:
    """The written ``*-sphere/-slice/-polar.png`` as RGB uint8 arrays, by kind (worker)."""
    import cv2

    out: dict[str, Any] = {}
    for p in paths:
        for kind in PREVIEWS:
            if Path(p).name.endswith(f"-{kind}.png"):
                img = cv2.imread(str(p), cv2.IMREAD_COLOR)
                if img is not None:
                    out[kind] = img[..., ::-1].copy()  # OpenCV's BGR to RGB
    return out


def export_exr(table: TabulatedBrdf, folder: str | Path, stem: str) -> list[Path]:
    """θh × θd EXR slices (float32, 1/sr) in ``folder`` (:func:`core.output.export.exr_slices`)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return core_export.exr_slices(table, folder, stem=stem)


def export_report(
    table: TabulatedBrdf,
    path: str | Path,
    *,
    session_dir: Path | None = None,
    reference: TabulatedBrdf | None = None,
) -> list[Path]:
    """The one-page HTML report (:func:`core.output.export.write_report`)."""
    session = Session.open(session_dir) if session_dir is not None else None
    return [core_export.write_report(table, Path(path), session=session, reference=reference)]


def export_everything(
    table: TabulatedBrdf,
    folder: str | Path,
    stem: str,
    *,
    session_dir: Path | None = None,
    reference: TabulatedBrdf | None = None,
    worker: Any = None,
) -> list[Path]:
    """MERL, EXR slices, PNGs and the report (:func:`core.output.export.export_all`), reporting
    each step to the page through ``worker``."""
    session = Session.open(session_dir) if session_dir is not None else None
    say = worker.report if worker is not None else None
    return core_export.export_all(
        table, folder, stem=stem, session=session, reference=reference, progress=say
    )


class ExportPage(Page):
    title = "6 · Export"

    def __init__(self, state, pool, parent=None) -> None:
        super().__init__(state, pool, parent)
        self.what = QComboBox()
        self.what.addItems([RECONSTRUCTION, MEASURED])
        self.what.currentTextChanged.connect(lambda _: self.on_shown())
        self.binary_button = QPushButton("Save MERL .binary…")
        self.binary_button.clicked.connect(self._ask_binary)
        self.exr_button = QPushButton("Save EXR slices…")
        self.exr_button.setToolTip("θh × θd slices at φd = 0, 45, 90, 135° as float32 OpenEXR")
        self.exr_button.clicked.connect(self._ask_exr)
        self.png_button = QPushButton("Save PNG previews…")
        self.png_button.clicked.connect(self._ask_previews)
        self.report_button = QPushButton("Save report…")
        self.report_button.setToolTip(
            "one self-contained HTML page: the session, calibration, coverage, metrics, previews"
        )
        self.report_button.clicked.connect(self._ask_report)
        self.all_button = QPushButton("Export all to a folder…")
        self.all_button.clicked.connect(self._ask_all)
        self.session_button = QPushButton("Export all into the session")
        self.session_button.setToolTip(
            "writes SESSION/reconstructions/<name>.binary, EXR slices, PNGs and the report"
        )
        self.session_button.clicked.connect(self.export_to_session)
        form = QFormLayout()
        form.addRow("Export:", self.what)
        self.reference_label = QLabel("")
        form.addRow("Reference:", self.reference_label)
        self.body.addLayout(form)
        row = QHBoxLayout()
        for b in (self.binary_button, self.exr_button, self.png_button, self.report_button):
            row.addWidget(b)
        row.addStretch(1)
        self.body.addLayout(row)
        row = QHBoxLayout()
        for b in (self.all_button, self.session_button):
            row.addWidget(b)
        row.addStretch(1)
        self.body.addLayout(row)
        self.files = QListWidget()
        self.files.setToolTip("the files written; the full path is each row's tooltip")
        self.panes = {
            "sphere": ImagePane("lit sphere (written PNG)"),
            "slice": ImagePane("θh × θd slice (written PNG)"),
            "polar": ImagePane("incidence plane (written PNG)"),
        }
        self.body.addWidget(QLabel("<b>Written</b>"))
        self.body.addWidget(self.files, 1)
        split = QSplitter()
        for pane in self.panes.values():
            split.addWidget(pane)
        self.body.addWidget(split, 2)
        self.written: list[Path] = []
        for sig in (state.reconstruction_changed, state.measured_changed, state.session_changed):
            sig.connect(self.on_shown)
        self.on_shown()

    def table(self) -> TabulatedBrdf | None:
        if self.what.currentText() == RECONSTRUCTION:
            return self.state.reconstruction
        return self.state.measured

    def _buttons(self) -> tuple[QPushButton, ...]:
        return (
            self.binary_button,
            self.exr_button,
            self.png_button,
            self.report_button,
            self.all_button,
        )

    def on_shown(self) -> None:
        t = self.table()
        ok = t is not None
        for b in self._buttons():
            b.setEnabled(ok)
        self.session_button.setEnabled(ok and self.state.session is not None)
        ref = self.state.reference
        self.reference_label.setText(
            f"{ref.name or 'a table'} (the report scores against it)"
            if ref is not None
            else "none (load one on Reconstruct for metrics in the report)"
        )
        if not ok:
            self.set_header(f"Nothing to export yet: no {self.what.currentText().split(' (')[0]}.")
        elif not self.written:
            where = " into the session" if self.state.session is not None else ""
            self.set_header(
                f"Ready to export <b>{t.name or 'the table'}</b> ({t.grid}): "
                f"<b>Export all{where}</b> writes the MERL file, EXR slices, previews and "
                "the report."
            )

    # -- asking where ---------------------------------------------------------------------
    def _ask_binary(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save MERL BRDF", "", "MERL BRDF (*.binary)")
        if path:
            self.export_binary(path if path.endswith(".binary") else path + ".binary")

    def _ask_exr(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Folder for the EXR slices")
        if folder:
            self.export_exr(folder)

    def _ask_previews(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Folder for the previews")
        if folder:
            self.export_previews(folder)

    def _ask_report(self) -> None:
        t = self.table()
        start = f"{self._stem(t)}-report.html" if t is not None else ""
        path, _ = QFileDialog.getSaveFileName(self, "Save report", start, "HTML (*.html)")
        if path:
            self.export_report(path if path.endswith(".html") else path + ".html")

    def _ask_all(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Folder for the export")
        if folder:
            self.export_all(folder)

    # -- writing (workers) ----------------------------------------------------------------
    def _stem(self, t: TabulatedBrdf) -> str:
        method = t.meta.get("method")
        base = "".join(c if c.isalnum() or c in "-_" else "-" for c in (t.name or "brdf"))
        return f"{base}-{method}" if method else base

    def _session_dir(self) -> Path | None:
        s = self.state.session
        return s if s is not None and (s / "session.json").is_file() else None

    def export_binary(self, path: str | Path) -> None:
        t = self.table()
        if t is not None:
            self._run(export_binary, t, path)

    def export_exr(self, folder: str | Path) -> None:
        t = self.table()
        if t is not None:
            self._run(export_exr, t, folder, self._stem(t))

    def export_previews(self, folder: str | Path) -> None:
        t = self.table()
        if t is not None:
            self._run(export_previews, t, folder, self._stem(t))

    def export_report(self, path: str | Path) -> None:
        t = self.table()
        if t is not None:
            self._run(
                export_report,
                t,
                path,
                session_dir=self._session_dir(),
                reference=self.state.reference,
            )

    def export_all(self, folder: str | Path) -> None:
        t = self.table()
        if t is not None:
            self._run(
                export_everything,
                t,
                Path(folder),
                self._stem(t),
                session_dir=self._session_dir(),
                reference=self.state.reference,
            )

    def export_to_session(self) -> None:
        session = self.state.session
        if session is not None:
            self.export_all(session / "reconstructions")

    def _run(self, fn: Any, *args: Any, **kwargs: Any) -> None:
        if self.pool.busy("export"):
            self.message("an export is already running", "warning")
            return
        self.set_header("Writing…", "busy")
        self.pool.start(
            fn,
            *args,
            name="export",
            on_yielded=lambda text: self.set_header(f"Writing… {text}", "busy"),
            on_returned=self._written,
            on_errored=self._failed,
            **kwargs,
        )

    def _failed(self, err: BaseException) -> None:
        self.set_header(f"Export failed: {err}", "error")
        self.error(err, "export")

    def _written(self, paths: list[Path]) -> None:
        self.written += paths
        folders = sorted({str(Path(p).parent) for p in paths})
        report = [p for p in paths if Path(p).suffix == ".html"]
        see = f"Open {Path(report[0]).name} for the one-page report. " if report else ""
        self.set_header(
            f"Written {len(paths)} file(s) to {', '.join(folders)}. {see}To reconstruct the "
            "session another way, go back to <b>Reconstruct</b> (or later: File → Open "
            "Session / Recent Sessions).",
            "done",
        )
        for p in paths:
            item = QListWidgetItem(f"{KINDS.get(Path(p).suffix, 'file')}: {Path(p).name}")
            item.setToolTip(str(p))
            self.files.addItem(item)
        self.files.scrollToBottom()
        self.message(f"exported {len(paths)} file(s)")
        if any(Path(p).suffix == ".png" for p in paths):
            self.pool.start(
                read_previews,
                list(paths),
                name="export-previews",
                on_returned=self._show_previews,
                on_errored=lambda err: self.error(err, "showing the previews"),
            )

    def _show_previews(self, images: dict[str, Any]) -> None:
        for kind, img in images.items():
            self.panes[kind].set_image(img)

    def kinds(self) -> set[str]:
        """Suffixes of everything written so far (``.binary``, ``.exr``, ``.png``, ``.html``)."""
        return {Path(p).suffix for p in self.written}
