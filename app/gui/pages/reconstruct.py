"""Reconstruct: from measured bins to a full table, by any registered method; compare it."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QSplitter,
    QWidget,
)

from core import corpus as corpora
from core import merl, metrics
from core.brdf import TabulatedBrdf
from core.plans import Plan
from core.reconstruct import METHODS, load_methods, reconstruct, sample

from ..images import ImagePane, SlicePane, polar_rgb8, slice_rgb8, sphere_rgb8
from ..state import AppState
from ..workers import WorkerPool
from .base import Page

#: Methods that fit a database of measured BRDFs; the page asks for a corpus for these.
CORPUS_METHODS = ("lincomb", "pca")
FROM_SCAN, FROM_FILE = "the scan's measured bins", "a MERL .binary file"


def reconstruct_job(
    *,
    measured: TabulatedBrdf | None,
    file: str | None,
    sample_plan: Plan | None,
    noise: float,
    method: str,
    plan: Plan | None,
    corpus_dir: str | None,
    reference: TabulatedBrdf | None,
    worker: Any,
) -> dict[str, Any]:
    """Load, reconstruct, render and score (worker thread); progress via ``worker.report``."""
    if file:
        worker.report(f"reading {file}…")
        measured = merl.load(file)
        if sample_plan is not None:
            worker.report(f"sampling it at plan {sample_plan.name}…")
            rng = np.random.default_rng(0)
            measured = sample(measured, sample_plan, noise=noise, rng=rng)
    if measured is None:
        raise ValueError("no measured table: scan first, or choose a MERL file")
    c = None
    if corpus_dir:
        worker.report(f"loading corpus {corpus_dir}…")
        c = corpora.load(corpus_dir)
    worker.check()
    worker.report(f"reconstructing with {method}…")
    started = time.perf_counter()
    result = reconstruct(method, measured, plan=plan, corpus=c)
    seconds = time.perf_counter() - started
    worker.check()
    worker.report("rendering previews…")
    out: dict[str, Any] = {
        "result": result,
        "seconds": seconds,
        "sphere": sphere_rgb8(result, size=256),
        "slice": slice_rgb8(result.values),
        "polar": polar_rgb8(result),
        "metrics": None,
    }
    if reference is not None:
        out["metrics"] = metrics.compare(result, reference)
    return out


class ReconstructPage(Page):
    title = "5 · Reconstruct"

    def __init__(self, state: AppState, pool: WorkerPool, parent: QWidget | None = None) -> None:
        super().__init__(state, pool, parent)
        load_methods()
        self.source = QComboBox()
        self.source.addItems([FROM_SCAN, FROM_FILE])
        self.file = QLineEdit()
        self.file.setPlaceholderText("MERL .binary file")
        file_button = QPushButton("Browse…")
        file_button.clicked.connect(lambda: self._browse_file(self.file))
        self.sample_it = QCheckBox("sample it at the current plan (as a scan would), noise")
        self.noise = QDoubleSpinBox(decimals=3, minimum=0.0, maximum=0.5, value=0.0)
        self.noise.setMaximumWidth(90)
        self.method = QComboBox()
        self.method.addItems(sorted(METHODS))
        if "pullpush" in METHODS:
            self.method.setCurrentText("pullpush")
        self.corpus = QLineEdit()
        self.corpus.setPlaceholderText(f"corpus folder (needed by {', '.join(CORPUS_METHODS)})")
        corpus_button = QPushButton("Browse…")
        corpus_button.clicked.connect(self._browse_corpus)
        self.reference_file = QLineEdit()
        self.reference_file.setPlaceholderText("reference MERL .binary for metrics (optional)")
        ref_button = QPushButton("Browse…")
        ref_button.clicked.connect(lambda: self._browse_file(self.reference_file))
        self.reference: TabulatedBrdf | None = None
        self.reference_file.editingFinished.connect(self._load_reference)

        form = QFormLayout()
        form.addRow("Measured:", self.source)
        form.addRow("File:", _row(self.file, file_button))
        form.addRow("", _row(self.sample_it, self.noise))
        form.addRow("Method:", self.method)
        form.addRow("Corpus:", _row(self.corpus, corpus_button))
        form.addRow("Reference:", _row(self.reference_file, ref_button))
        self.body.addLayout(form)

        self.run_button = QPushButton("Reconstruct")
        self.run_button.clicked.connect(self.run)
        self.abort_button = QPushButton("Abort")
        self.abort_button.setEnabled(False)
        self.abort_button.clicked.connect(self.abort)
        self.progress = QProgressBar()
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress_text = QLabel("")
        row = QHBoxLayout()
        row.addWidget(self.run_button)
        row.addWidget(self.abort_button)
        row.addWidget(self.progress, 1)
        row.addWidget(self.progress_text)
        self.body.addLayout(row)

        self.sphere = ImagePane("lit sphere")
        self.slice = SlicePane()
        self.polar = ImagePane("incidence plane, θi = 45° (log)")
        split = QSplitter()
        for w in (self.sphere, self.slice, self.polar):
            split.addWidget(w)
        split.setSizes([300, 380, 420])
        self.body.addWidget(split, 1)
        self.metrics = QLabel("Load a reference BRDF to see error metrics.")
        self.metrics.setTextFormat(Qt.TextFormat.RichText)
        self.body.addWidget(self.metrics)

        self.result: dict[str, Any] | None = None
        self.worker = None
        self._started = 0.0
        self.clock = QTimer(self)  # elapsed time while a method runs (they report no progress)
        self.clock.setInterval(200)
        self.clock.timeout.connect(self._tick)
        self.method.currentTextChanged.connect(self._method_changed)
        state.measured_changed.connect(self.on_shown)
        self._method_changed(self.method.currentText())
        self.on_shown()

    # -- inputs ---------------------------------------------------------------------------
    def _browse_file(self, target: QLineEdit) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "MERL BRDF", "", "MERL BRDF (*.binary)")
        if path:
            target.setText(path)
            if target is self.reference_file:
                self._load_reference()
            else:
                self.source.setCurrentText(FROM_FILE)

    def _browse_corpus(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Corpus folder")
        if path:
            self.corpus.setText(path)

    def _method_changed(self, name: str) -> None:
        needs = name in CORPUS_METHODS
        self.corpus.setEnabled(needs)
        fn = METHODS.get(name)
        doc = (fn.__doc__ or "").strip().splitlines()[0] if fn and fn.__doc__ else name
        self.method.setToolTip(doc)

    def set_reference(self, table: TabulatedBrdf | None) -> None:
        self.reference = table
        self.state.reference = table  # the Export page's report scores against it too
        if table is not None:
            self.metrics.setText(f"Reference: <b>{table.name or 'table'}</b> (metrics after a run)")

    def _load_reference(self) -> None:
        path = self.reference_file.text().strip()
        if not path:
            self.set_reference(None)
            return
        self.pool.start(
            merl.load,
            path,
            name="load-reference",
            on_returned=self.set_reference,
            on_errored=lambda err: self.error(err, "reference"),
        )

    def on_shown(self) -> None:
        if self.worker is not None and not self.worker.done:
            return
        m = self.state.measured
        if m is not None:
            n = int(np.sum(np.any(np.isfinite(m.values), axis=0)))
            if self.result is None:
                self.set_header(
                    f"The scan measured {n:,} bins of <b>{m.name}</b>. Pick a method and press "
                    "<b>Reconstruct</b>."
                )
        elif self.result is None:
            self.set_header(
                "No scan yet: scan first, or choose a MERL file (tick <i>sample it</i> to see "
                "how a method does from a plan's bins)."
            )

    # -- running --------------------------------------------------------------------------
    def run(self) -> None:
        if self.worker is not None and not self.worker.done:
            return
        from_file = self.source.currentText() == FROM_FILE
        file = self.file.text().strip() if from_file else None
        if from_file and not file:
            self.set_header("Choose a MERL file first.", "error")
            return
        method = self.method.currentText()
        corpus_dir = self.corpus.text().strip() if method in CORPUS_METHODS else None
        self._started = time.monotonic()
        self.progress.setRange(0, 0)  # busy: the methods report no fraction
        self.run_button.setEnabled(False)
        self.abort_button.setEnabled(True)
        self.clock.start()
        self.set_header(f"Reconstructing with <b>{method}</b>…", "busy")
        self.worker = self.pool.start(
            reconstruct_job,
            name="reconstruct",
            measured=None if from_file else self.state.measured,
            file=file,
            sample_plan=self.state.plan if (from_file and self.sample_it.isChecked()) else None,
            noise=self.noise.value(),
            method=method,
            plan=self.state.plan,
            corpus_dir=corpus_dir or None,
            reference=self.reference,
            on_yielded=lambda text: self.progress_text.setText(str(text)),
            on_returned=self._done,
            on_errored=self._failed,
            on_finished=self._finished,
        )

    def abort(self) -> None:
        if self.worker is not None:
            self.worker.abort()  # takes effect between the stages of the job

    def _tick(self) -> None:
        self.progress.setFormat(f"{time.monotonic() - self._started:.1f} s")

    def _done(self, out: dict[str, Any]) -> None:
        self.result = out
        result: TabulatedBrdf = out["result"]
        self.state.set_reconstruction(result)
        self.sphere.set_image(out["sphere"])
        self.slice.set_image(out["slice"])
        self.polar.set_image(out["polar"])
        m = out["metrics"]
        if m is not None:
            self.metrics.setText(
                f"Against the reference ({m['bins']:,} bins): relative RMS "
                f"<b>{100 * m['relative_rms']:.2f} %</b>, cosine-weighted RMS "
                f"<b>{100 * m['cosine_weighted_rms']:.2f} %</b>, log-RMSE "
                f"<b>{m['log_rmse']:.4f}</b>"
            )
        self.set_header(
            f"Reconstructed with <b>{result.meta.get('method')}</b> in {out['seconds']:.2f} s. "
            "Try another method, or go on to <b>Export</b>.",
            "done",
        )

    def _failed(self, err: BaseException) -> None:
        self.set_header(f"Reconstruction failed: {err}", "error")
        self.error(err, "reconstruct")

    def _finished(self) -> None:
        self.clock.stop()
        self.progress.setRange(0, 1)
        self.progress.setValue(1 if self.result else 0)
        self.progress_text.setText("")
        self.run_button.setEnabled(True)
        self.abort_button.setEnabled(False)
        if self.worker is not None and self.worker.aborted:
            self.set_header("Reconstruction aborted.", "error")

    def shutdown(self) -> None:
        self.clock.stop()


def _row(*widgets: QWidget) -> QWidget:
    w = QWidget()
    lay = QHBoxLayout(w)
    lay.setContentsMargins(0, 0, 0, 0)
    for x in widgets:
        lay.addWidget(x, 1 if isinstance(x, QLineEdit) else 0)
    lay.addStretch(0 if any(isinstance(x, QLineEdit) for x in widgets) else 1)
    return w
