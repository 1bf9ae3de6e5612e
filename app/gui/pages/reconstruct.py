"""Reconstruct: from measured bins to a full table, by any registered method; compare it."""

from __future__ import annotations

import time
from pathlib import Path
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

from core import merl, metrics
from core.acquisition.session import Session
from core.brdf import TabulatedBrdf
from core.grid import MERL_GRID, Grid
from core.materials import corpus as corpora
from core.output import preview
from core.plans import Plan
from core.reconstruction.reconstruct import (
    CORPUS_METHODS,
    METHODS,
    load_methods,
    reconstruct,
    sample,
)

from ... import missing_bins
from ...session_reconstruction import reconstruct_session
from ..images import ImagePane, IncidencePane, SlicePane, incidence_curves, sphere_rgb8
from ..state import AppState
from ..user_folders import user_data
from ..workers import WorkerPool
from .base import Page

FROM_SCAN, FROM_FILE = "the scan's measured bins", "a MERL .binary file"


def corpus_folder(root: Path, source: str, grid: Grid) -> Path:
    """Where the page keeps the corpus it builds from ``source`` on ``grid``."""
    kind = source.split(":", 1)[0]
    return Path(root) / f"{kind}-{grid.n_th}x{grid.n_td}x{grid.n_pd}"


def simulated_material(info: dict[str, Any]) -> str | None:
    """The simulated camera's material spec a session recorded, else None (a real sample)."""
    material = info.get("material") if isinstance(info, dict) else None
    spec = material.get("spec") if isinstance(material, dict) else None
    return str(spec) if spec else None


def tabulate_spec(spec: str, grid: Grid) -> TabulatedBrdf:
    """The simulated sample's truth on ``grid`` (worker): a :mod:`core.materials.models` spec
    tabulated, or a MERL file as the simulated camera renders it (the file itself when it is
    on ``grid``, else its trilinear lookup tabulated)."""
    from core.materials.models.registry import parse_spec
    from core.tabulate import tabulate

    path = Path(spec).expanduser()
    if path.suffix == ".binary" or path.is_file():
        table = merl.load(path)
        if table.grid == grid:
            return table
        return tabulate(table.eval_trilinear, grid, name=f"simulated {path.name}")
    return tabulate(parse_spec(spec).eval, grid, name=f"simulated {spec}")


def build_corpus_job(*, source: str, folder: Path, grid: Grid, worker: Any) -> Path:
    """Build (or reuse) the corpus in ``folder`` (worker); its folder.

    A corpus already there on the same grid is reused: building takes seconds on a small
    grid but minutes at MERL resolution.
    """
    try:
        existing = corpora.load(folder)
    except Exception:  # none yet, or a broken one: build it again
        existing = None
    if existing is not None and existing.grid == grid:
        worker.report(f"using the corpus in {folder}")
        return folder

    def progress(done: int, total: int, name: str) -> None:
        worker.check()  # abort between materials
        worker.report(f"corpus: {done} of {total} materials ({name})")

    worker.report(f"building a corpus from {source} on {grid}…")
    corpora.build(source, folder, grid=grid, progress=progress)
    return folder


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
    session: Path | None = None,
) -> dict[str, Any]:
    """Load, reconstruct, render and score (worker thread); progress via ``worker.report``.

    ``session``: the folder ``measured`` comes from; the result is kept there with its
    provenance (:func:`app.session_reconstruction.reconstruct_session`, as the CLI does).
    """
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
    kept = None
    if session is not None and not file:
        made = reconstruct_session(
            Session.open(session), method, plan=plan, corpus=c, measured=measured
        )
        result, seconds, kept = made.result, made.seconds, made.kept
    else:
        started = time.perf_counter()
        result = reconstruct(method, measured, plan=plan, corpus=c)
        seconds = time.perf_counter() - started
    worker.check()
    worker.report("rendering previews…")
    out: dict[str, Any] = {
        "result": result,
        "seconds": seconds,
        "kept": kept,
        "sphere": sphere_rgb8(result, size=256),
        "slice": preview.slice_rgb8(result.values),
        "polar": incidence_curves(result),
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
        self.corpus_build = QPushButton("Build corpus")
        self.corpus_build.setToolTip(
            "tabulate a corpus of BRDFs on the measured table's grid (seconds on a small "
            "grid); brdflab corpus build makes others"
        )
        self.corpus_build.clicked.connect(self.build_corpus)
        #: What Build corpus tabulates, and where it keeps the corpora it builds.
        self.corpus_source = corpora.default_source()
        self.corpus_root = _user_corpora()
        self.reference_file = QLineEdit()
        self.reference_file.setPlaceholderText("reference MERL .binary for metrics (optional)")
        ref_button = QPushButton("Browse…")
        ref_button.clicked.connect(lambda: self._browse_file(self.reference_file))
        self.truth_button = QPushButton("Simulated sample")
        self.truth_button.setToolTip(
            "compare with the material the simulated camera photographed (tabulated on the "
            "measured grid): the truth of a simulated session"
        )
        self.truth_button.clicked.connect(self.use_simulated_truth)
        self.reference: TabulatedBrdf | None = None
        self.reference_file.editingFinished.connect(self._load_reference)

        form = QFormLayout()
        form.addRow("Measured:", self.source)
        form.addRow("File:", _row(self.file, file_button))
        form.addRow("", _row(self.sample_it, self.noise))
        form.addRow("Method:", self.method)
        form.addRow("Corpus:", _row(self.corpus, corpus_button, self.corpus_build))
        form.addRow("Reference:", _row(self.reference_file, ref_button, self.truth_button))
        self.file_row = (self.file, file_button, self.sample_it, self.noise)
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
        self.polar = IncidencePane()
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
        state.session_changed.connect(self._session_changed)
        self.source.currentTextChanged.connect(self._source_changed)
        self._source_changed(self.source.currentText())
        self._session_changed()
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
        self.corpus_build.setEnabled(needs and not self._building())
        fn = METHODS.get(name)
        doc = (fn.__doc__ or "").strip().splitlines()[0] if fn and fn.__doc__ else name
        self.method.setToolTip(doc)
        if needs and not self.corpus.text().strip() and not self._running():
            self.set_header(
                f"<b>{name}</b> fits a corpus of measured BRDFs: <b>Browse…</b> to a corpus "
                "folder (<tt>brdflab corpus build</tt>), or press <b>Build corpus</b> to make "
                "one on this grid, then <b>Reconstruct</b>."
            )
        elif not self._running():
            self.on_shown()

    def _running(self) -> bool:
        return self.worker is not None and not self.worker.done

    def _building(self) -> bool:
        return self.pool.busy("build-corpus")

    def _grid(self) -> Grid:
        """The grid a corpus must have: the measured table's, else the plan's, else MERL's."""
        if self.state.measured is not None:
            return self.state.measured.grid
        if self.state.plan is not None:
            return self.state.plan.grid
        return MERL_GRID

    def build_corpus(self) -> None:
        """Build (or reuse) a corpus on the current grid in a worker; then use it."""
        if self._building():
            return
        grid = self._grid()
        folder = corpus_folder(self.corpus_root, self.corpus_source, grid)
        self.corpus_build.setEnabled(False)
        self.set_header(f"Building a corpus on {grid} from {self.corpus_source}…", "busy")
        self.pool.start(
            build_corpus_job,
            name="build-corpus",
            source=self.corpus_source,
            folder=folder,
            grid=grid,
            on_yielded=lambda text: self.progress_text.setText(str(text)),
            on_returned=self._corpus_built,
            on_errored=lambda err: (
                self.set_header(f"Cannot build the corpus: {err}", "error"),
                self.error(err, "corpus"),
            ),
            on_finished=self._corpus_finished,
        )

    def _corpus_built(self, folder: Path) -> None:
        self.corpus.setText(str(folder))
        self.set_header(
            f"Corpus ready in {folder}. Press <b>Reconstruct</b> with "
            f"<b>{self.method.currentText()}</b>.",
            "todo",
        )

    def _corpus_finished(self) -> None:
        self.progress_text.setText("")
        self.corpus_build.setEnabled(self.method.currentText() in CORPUS_METHODS)

    def _source_changed(self, text: str) -> None:
        # The file and its sampling mean nothing for the scan's own bins.
        for w in self.file_row:
            w.setEnabled(text == FROM_FILE)

    def _session_changed(self) -> None:
        self.truth_button.setEnabled(simulated_material(self.state.session_info) is not None)

    def use_simulated_truth(self) -> None:
        """Use the session's simulated material, tabulated on the measured grid, as reference."""
        spec = simulated_material(self.state.session_info)
        if spec is None:
            self.set_header("This session photographed a real sample: no simulated truth.", "error")
            return
        self.reference_file.clear()
        self.pool.start(
            tabulate_spec,
            spec,
            self._grid(),
            name="load-reference",
            on_returned=self.set_reference,
            on_errored=lambda err: self.error(err, "reference"),
        )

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
        if method in CORPUS_METHODS and not corpus_dir:
            self.set_header(
                f"<b>{method}</b> needs a corpus: <b>Browse…</b> to one, or press "
                "<b>Build corpus</b>.",
                "error",
            )
            return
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
            session=None if from_file else self._session_folder(),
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
        self.polar.set_curves(out["polar"])
        m = out["metrics"]
        if m is not None:
            self.metrics.setText(
                f"Against the reference ({m['bins']:,} bins): relative RMS "
                f"<b>{100 * m['relative_rms']:.2f} %</b>, cosine-weighted RMS "
                f"<b>{100 * m['cosine_weighted_rms']:.2f} %</b>, log-RMSE "
                f"<b>{m['log_rmse']:.4f}</b>"
            )
        note = missing_bins.note(result)
        missing = f"{note[0].upper()}{note[1:]}. " if note else ""
        kept = f"Kept in the session as {out['kept'].name}. " if out["kept"] else ""
        self.set_header(
            f"Reconstructed with <b>{result.meta.get('method')}</b> in {out['seconds']:.2f} s. "
            f"{missing}{kept}Try another method, or go on to <b>Export</b>.",
            "done",
        )

    def _session_folder(self) -> Path | None:
        """The session the measured table is (its trimmed means, as ``measured_table`` gives
        them), where the result is kept; None for any other table (a scan's running means after
        an abort, a file, an earlier session's)."""
        folder, measured = self.state.session, self.state.measured
        if folder is None or measured is None or not (Path(folder) / "session.json").is_file():
            return None
        of = measured.meta.get("session")
        if of is None or Path(of).resolve() != Path(folder).resolve():
            return None
        return Path(folder)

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


def _user_corpora() -> Path:
    return user_data("corpora")


def _row(*widgets: QWidget) -> QWidget:
    w = QWidget()
    lay = QHBoxLayout(w)
    lay.setContentsMargins(0, 0, 0, 0)
    for x in widgets:
        lay.addWidget(x, 1 if isinstance(x, QLineEdit) else 0)
    lay.addStretch(0 if any(isinstance(x, QLineEdit) for x in widgets) else 1)
    return w
