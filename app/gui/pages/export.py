"""Export: the reconstruction (or the measured bins) as MERL .binary, and PNG previews."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from PySide6.QtWidgets import QComboBox, QFileDialog, QFormLayout, QHBoxLayout, QPushButton

from core import merl, preview
from core.brdf import TabulatedBrdf

from ..images import polar_rgb8, slice_rgb8, sphere_rgb8
from .base import Page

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
        preview.write_png(folder / f"{stem}-slice.png", slice_rgb8(table.values)),
        preview.write_png(folder / f"{stem}-polar.png", polar_rgb8(table, size=800)),
    ]


class ExportPage(Page):
    title = "6 · Export"

    def __init__(self, state, pool, parent=None) -> None:
        super().__init__(state, pool, parent)
        self.what = QComboBox()
        self.what.addItems([RECONSTRUCTION, MEASURED])
        self.what.currentTextChanged.connect(lambda _: self.on_shown())
        self.binary_button = QPushButton("Save MERL .binary…")
        self.binary_button.clicked.connect(self._ask_binary)
        self.png_button = QPushButton("Save PNG previews…")
        self.png_button.clicked.connect(self._ask_previews)
        self.session_button = QPushButton("Export into the session")
        self.session_button.setToolTip("writes SESSION/reconstructions/<name>.binary and PNGs")
        self.session_button.clicked.connect(self.export_to_session)
        form = QFormLayout()
        form.addRow("Export:", self.what)
        self.body.addLayout(form)
        row = QHBoxLayout()
        for b in (self.binary_button, self.png_button, self.session_button):
            row.addWidget(b)
        row.addStretch(1)
        self.body.addLayout(row)
        self.body.addStretch(1)
        self.written: list[Path] = []
        for sig in (state.reconstruction_changed, state.measured_changed, state.session_changed):
            sig.connect(self.on_shown)
        self.on_shown()

    def table(self) -> TabulatedBrdf | None:
        if self.what.currentText() == RECONSTRUCTION:
            return self.state.reconstruction
        return self.state.measured

    def on_shown(self) -> None:
        t = self.table()
        ok = t is not None
        for b in (self.binary_button, self.png_button):
            b.setEnabled(ok)
        self.session_button.setEnabled(ok and self.state.session is not None)
        if not ok:
            self.set_header(f"Nothing to export yet: no {self.what.currentText().split(' (')[0]}.")
        elif not self.written:
            self.set_header(f"Ready to export <b>{t.name or 'the table'}</b> ({t.grid}).")

    def _ask_binary(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save MERL BRDF", "", "MERL BRDF (*.binary)")
        if path:
            self.export_binary(path if path.endswith(".binary") else path + ".binary")

    def _ask_previews(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Folder for the previews")
        if folder:
            self.export_previews(folder)

    def _stem(self, t: TabulatedBrdf) -> str:
        method = t.meta.get("method")
        base = "".join(c if c.isalnum() or c in "-_" else "-" for c in (t.name or "brdf"))
        return f"{base}-{method}" if method else base

    def export_binary(self, path: str | Path) -> None:
        t = self.table()
        if t is not None:
            self._run(export_binary, t, path)

    def export_previews(self, folder: str | Path) -> None:
        t = self.table()
        if t is not None:
            self._run(export_previews, t, folder, self._stem(t))

    def export_to_session(self) -> None:
        t, session = self.table(), self.state.session
        if t is None or session is None:
            return
        out = session / "reconstructions"

        def job() -> list[Path]:
            out.mkdir(exist_ok=True)
            stem = self._stem(t)
            return [merl.save(t, out / f"{stem}.binary"), *export_previews(t, out, stem)]

        self._run(job)

    def _run(self, fn: Any, *args: Any) -> None:
        self.set_header("Writing…", "busy")
        self.pool.start(
            fn,
            *args,
            name="export",
            on_returned=self._written,
            on_errored=lambda err: (self.set_header(f"Export failed: {err}", "error"),),
        )

    def _written(self, paths: list[Path]) -> None:
        self.written += paths
        names = "<br>".join(str(p) for p in paths)
        self.set_header(f"Written:<br>{names}", "done")
        self.message(f"exported {len(paths)} file(s)")
