"""Plan: pick what the scan measures — dense, CWB, 800-point, or our few-sample method — and
see the arm angles the scan planner picks for it on the rig, with the estimated scan time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from core import plans
from core.grid import Grid
from core.planning.photo_plan import is_photo_plan
from core.plans import ARM_ANGLES, Plan

from ..arm_polar import ArmPolar, format_duration, schedule_for
from ..images import SlicePane, theta_h_ticks
from ..quick_plan import QUICK_GRID, quick_plan
from ..state import AppState
from ..workers import WorkerPool
from .base import Page

MERL_GRID = Grid(90, 90, 180)
#: How the list names each plan method; anything else is a method of ours.
KNOWN_METHODS = {
    "dense": "Dense: every valid bin",
    "cwb": "CWB (Common Wavelet Basis)",
    "lincomb": "Linear combination, 800 samples",
    "demo": "Quick: a small first-measurement plan",
    "pca": "Our few-sample method (log-PCA)",
}
#: Methods of ours, listed as "our few-sample method" (any unknown method is one too).
OUR_METHODS = ("pca",)
DENSE = "<dense>"
#: The list key of the quick first-measurement plan, built on the spot for the rig.
QUICK = "<quick>"


def method_label(method: str) -> str:
    return KNOWN_METHODS.get(method, f"Our few-sample method ({method})")


def is_ours(method: str) -> bool:
    return method in OUR_METHODS or method not in KNOWN_METHODS


def photo_count(plan: Plan) -> int:
    """How many photos a photo plan takes (0 for a bin plan)."""
    return int(np.size(plan.data.get(ARM_ANGLES, ()))) if is_photo_plan(plan) else 0


def plan_label(plan: Plan) -> str:
    """The list's line for a plan: a photo plan's photos, rig and predicted error first."""
    if not is_photo_plan(plan):
        return f"{plan.name} — {method_label(plan.method)}, {plan.n_samples:,} samples"
    cw = plan.meta.get("predicted", {}).get("cosine_weighted_rms", {}).get("median")
    predicted = f", predicted error {100 * cw:.1f} % (cosine-weighted)" if cw is not None else ""
    rig = plan.meta.get("rig", "?")
    return f"{plan.name} — {photo_count(plan)} photos on rig {rig}{predicted}"


def plan_stats(plan: Plan) -> dict[str, Any]:
    """What the page shows of a plan (numpy, worker-safe): summary, bins per θh, coverage."""
    i_th, i_td, _ = plan.grid.unravel(np.unique(plan.bins))
    per_th = np.bincount(i_th, minlength=plan.grid.n_th)
    cover = np.zeros((plan.grid.n_th, plan.grid.n_td))
    np.add.at(cover, (i_th, i_td), 1.0)
    cover /= plan.grid.n_pd
    return {"summary": plan.summary(), "per_theta_h": per_th, "coverage": cover}


def load_entry(
    key: str, grid: Grid = MERL_GRID, *, rig: Any = "sim"
) -> tuple[Plan, dict[str, Any]]:
    """The plan a list entry names (worker): dense, the quick plan for ``rig``, or a file."""
    if key == DENSE:
        plan = plans.dense(grid)
    elif key == QUICK:
        plan = quick_plan(rig)
    else:
        plan = plans.load(key)
    return plan, plan_stats(plan)


def coverage_rgb8(cover: np.ndarray) -> np.ndarray:
    """Coverage in [0, 1] as a colour-mapped image (viridis), rows θh, columns θd."""
    lut = pg.colormap.get("viridis").getLookupTable(0.0, 1.0, 256)
    idx = np.clip(np.round(cover * 255), 0, 255).astype(np.intp)
    return lut[idx][..., :3].astype(np.uint8)


class PlanPage(Page):
    title = "3 · Plan"

    def __init__(self, state: AppState, pool: WorkerPool, parent: QWidget | None = None) -> None:
        super().__init__(state, pool, parent)
        self.list = QListWidget()
        self.list.setWordWrap(True)
        self.list.currentItemChanged.connect(self._selected)
        refresh = QPushButton("Refresh")
        refresh.clicked.connect(self.refresh)
        self.folder = QLabel()
        self.folder.setWordWrap(True)
        left = QVBoxLayout()
        left.addWidget(QLabel("<b>Plans</b>"))
        left.addWidget(self.list, 1)
        left.addWidget(self.folder)
        left.addWidget(refresh)
        left_w = QWidget()
        left_w.setLayout(left)

        self.summary = QLabel("Select a plan.")
        self.summary.setWordWrap(True)
        self.summary.setTextFormat(Qt.TextFormat.RichText)
        self.summary.setAlignment(Qt.AlignmentFlag.AlignTop)
        self.bars = pg.PlotWidget(enableMenu=False)
        self.bars.setBackground("#202024")
        self.bars.setLabel("bottom", "θh")
        self.bars.setLabel("left", "bins")
        self.bars.setTitle("bins per θh bin")
        self.bars.setMouseEnabled(False, False)
        self.bars.hideButtons()
        self.bar_item: pg.BarGraphItem | None = None
        self.coverage = SlicePane("coverage (share of φd bins)")
        self.polar = ArmPolar()
        self.schedule_text = QLabel("Pick a plan to see the arm angles the scan would use.")
        self.schedule_text.setWordWrap(True)
        self.schedule_text.setTextFormat(Qt.TextFormat.RichText)
        self.schedule_text.setAlignment(Qt.AlignmentFlag.AlignTop)
        top = QHBoxLayout()
        top.addWidget(self.summary, 1)
        top.addWidget(self.schedule_text, 1)
        plots = QHBoxLayout()
        plots.addWidget(self.bars, 2)
        plots.addWidget(self.coverage, 2)
        plots.addWidget(self.polar, 3)
        right = QVBoxLayout()
        right.addLayout(top)
        right.addLayout(plots, 1)
        right_w = QWidget()
        right_w.setLayout(right)
        split = QSplitter()
        split.addWidget(left_w)
        split.addWidget(right_w)
        split.setSizes([260, 900])
        self.body.addWidget(split, 1)
        self.stats: dict[str, Any] | None = None
        #: The scan planner's answer for the current plan on the current rig (a dict, see
        #: :func:`app.gui.arm_polar.schedule_for`), and whether another is wanted.
        self.schedule: dict[str, Any] | None = None
        self._schedule_again = False
        for sig in (state.rig_changed, state.calibration_changed):
            sig.connect(self.plan_schedule)
        self.refresh()

    def refresh(self) -> None:
        """List the plan folder's plans, dense first."""
        folder = plans.plan_folder(self.state.plan_folder)
        self.folder.setText(f"Plan folder: {folder}")
        self.list.clear()
        g = QUICK_GRID
        self._add(
            QUICK,
            f"quick first measurement — about 150 bins on {g.n_th}×{g.n_td}×{g.n_pd}, "
            "a few arm angles (built now)",
        )
        self._add(
            DENSE, "dense — every valid bin at MERL resolution (built now; hundreds of arm angles)"
        )
        found = []
        for path in plans.list_plans(folder):
            try:
                p = plans.load(path)
            except Exception as err:  # one bad file must not hide the others
                self.error(err, "plan folder")
                continue
            found.append((path, p))
        ours = [(path, p) for path, p in found if is_ours(p.method)]
        # Photo plans first: on a sphere rig a photo is the unit of cost (fewest first).
        found.sort(key=lambda f: (not is_photo_plan(f[1]), photo_count(f[1]), f[1].name))
        for path, p in found:
            self._add(str(path), plan_label(p))
        if ours:
            self.set_header(
                "Pick a plan. <b>Our few-sample method</b> is listed: "
                + ", ".join(p.name for _, p in ours),
            )
        elif not found:
            self.set_header(
                "Pick a plan. No plan files in the plan folder yet: for a first measurement "
                "pick <b>quick first measurement</b> (a few arm angles); <b>dense</b> at MERL "
                "resolution needs hundreds. Make CWB, 800-point and few-sample plans with "
                "<tt>brdflab analyze</tt>."
            )
        else:
            self.set_header("Pick a plan to see what it measures.")

    def _add(self, key: str, text: str) -> None:
        item = QListWidgetItem(text)
        item.setData(Qt.ItemDataRole.UserRole, key)
        self.list.addItem(item)

    def keys(self) -> list[str]:
        return [self.list.item(i).data(Qt.ItemDataRole.UserRole) for i in range(self.list.count())]

    def select(self, key: str) -> None:
        self.list.setCurrentRow(self.keys().index(key))

    def _selected(self, item: QListWidgetItem | None, _previous: Any = None) -> None:
        if item is None:
            return
        key = item.data(Qt.ItemDataRole.UserRole)
        self.set_header(f"Loading plan {Path(key).stem if key != DENSE else 'dense'}…", "busy")
        self.pool.start(
            load_entry,
            key,
            rig=self.state.rig_config() or self.state.rig_source,
            name="plan-load",
            on_returned=self._loaded,
            on_errored=lambda err: (self.set_header(f"Cannot use this plan: {err}", "error"),),
        )

    def show_plan(self, plan: Plan, stats: dict[str, Any] | None = None) -> None:
        """Use ``plan`` (also for plans made elsewhere, e.g. a session's)."""
        self._loaded((plan, stats or plan_stats(plan)))

    def _loaded(self, result: tuple[Plan, dict[str, Any]]) -> None:
        plan, stats = result
        self.stats = stats
        self.state.set_plan(plan)
        s = stats["summary"]
        rows = "".join(
            f"<tr><td>{k}&nbsp;&nbsp;</td><td>{f'{v:,}' if isinstance(v, int) else v}</td></tr>"
            for k, v in s.items()
            if not isinstance(v, list | dict) or k == "grid"
        )
        self.summary.setText(
            f"<b>{plan.name}</b> — {method_label(plan.method)}<table>{rows}</table>"
        )
        per = stats["per_theta_h"]
        if self.bar_item is not None:
            self.bars.removeItem(self.bar_item)
        self.bar_item = pg.BarGraphItem(
            x=np.arange(per.size) + 0.5, height=per, width=0.9, brush="#6f9be0"
        )
        self.bars.addItem(self.bar_item)
        # A narrow plot: the sparse labels (the dense ones overlap below 10°).
        self.bars.getAxis("bottom").setTicks([theta_h_ticks(per.size, sparse=True)])
        self.bars.setXRange(0, per.size, padding=0)
        self.coverage.set_image(coverage_rgb8(stats["coverage"]))
        self.set_header(
            f"Plan <b>{plan.name}</b> chosen: {s['bins']:,} bins, {s['samples']:,} samples. "
            "Go on to <b>Scan</b>.",
            "done",
        )
        self.plan_schedule()

    # -- arm angles and scan time (app.scan_estimate, in a worker) ----------------------------
    def plan_schedule(self) -> None:
        """Plan the arm angles of the current plan on the rig (a worker; one at a time)."""
        plan = self.state.plan
        if plan is None:
            return
        if self.pool.busy("plan-schedule"):
            self._schedule_again = True  # the plan or rig changed meanwhile: plan again after
            return
        self._schedule_again = False
        rig = self.state.rig_config() or self.state.rig_source
        self.schedule_text.setText(
            f"Planning the arm angles of <b>{plan.name}</b> on the rig… "
            f"({np.unique(plan.bins).size:,} bins)"
        )
        self.pool.start(
            schedule_for,
            rig,
            plan,
            calibration=self.state.calibration,
            name="plan-schedule",
            on_returned=self._scheduled,
            on_errored=self._schedule_failed,
            on_finished=self._schedule_finished,
        )

    def _scheduled(self, result: dict[str, Any]) -> None:
        plan = self.state.plan
        if plan is None or result["plan"] is not plan:
            return  # an answer for a plan no longer chosen; another is on its way
        self.schedule = result
        sched = result["schedule"]
        self.polar.show_schedule(sched.angles_deg, limits=result["limits"])
        n = sched.bins.size
        covered = int(np.sum(sched.expected >= sched.min_samples))
        geometry = "calibrated" if result["calibrated"] else "nominal"
        unreach = sched.unreachable.size
        warn = " style='color:#fc6'" if unreach else ""
        self.schedule_text.setText(
            f"<b>Scan on rig {result['rig']}</b> ({geometry} geometry)<table>"
            f"<tr><td>arm angles&nbsp;&nbsp;</td><td><b>{sched.angles_deg.size}</b></td></tr>"
            f"<tr><td>estimated time</td><td><b>{format_duration(sched.estimated_s)}</b>"
            f"</td></tr>"
            f"<tr><td>arm travel</td><td>{sched.travel_deg:.0f}°</td></tr>"
            f"<tr><td>covered (≥ {sched.min_samples} samples)</td>"
            f"<td>{covered:,} of {n:,} bins</td></tr>"
            f"<tr><td>under-sampled</td><td>{sched.undersampled.size:,}</td></tr>"
            f"<tr{warn}><td>unreachable</td><td>{unreach:,} bins no arm angle sees</td></tr>"
            "</table>"
        )

    def _schedule_failed(self, err: BaseException) -> None:
        self.schedule = None
        self.polar.show_schedule(np.empty(0))
        self.schedule_text.setText(f"<span style='color:#f77'>Cannot plan the arm angles: {err}")
        self.error(err, "scan planner")

    def _schedule_finished(self) -> None:
        if self._schedule_again:
            self.plan_schedule()
