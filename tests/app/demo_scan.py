"""A scan source for page tests: the plan's bins filled from a material, no rig.

The Scan page runs any :class:`app.gui.scan_source.ScanSource`; this one makes the page's live
preview, progress, pause and abort testable in milliseconds, without devices.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from app.gui.scan_source import DEFAULT_MATERIAL, ScanEvent
from core.brdf import TabulatedBrdf
from core.plans import Plan
from core.reconstruction.reconstruct import sample


class DemoScan:
    """A demo scan: the plan's bins filled from a material model, one θd group per "angle".

    On the simulated bench the arm angle is the phase angle between light and camera, and
    every sphere pixel of one photograph has θd = angle / 2; so one arm angle fills one θd
    column of the table, which is the order bins fill here.

    Parameters
    ----------
    plan
        Bins to fill.
    material
        A :mod:`core.materials.models` spec (``"ggx(roughness=0.2,fresnel=gold)"``) or a table on
        the plan's grid.
    noise
        Relative measurement noise (e.g. 0.02).
    pace_s
        Wall time per simulated arm angle (0 in tests), spent in an abortable wait.
    """

    session = None

    def __init__(
        self,
        plan: Plan,
        material: str | TabulatedBrdf = DEFAULT_MATERIAL,
        *,
        noise: float = 0.01,
        pace_s: float = 0.15,
        seed: int = 0,
    ) -> None:
        self.plan = plan
        self.material = material
        self.noise = noise
        self.pace_s = pace_s
        self.seed = seed
        name = material if isinstance(material, str) else material.name
        self.label = f"DEMO scan: plan {plan.name}, material {name} (no camera, no motion)"

    def truth(self) -> TabulatedBrdf:
        if isinstance(self.material, TabulatedBrdf):
            return self.material
        from core.materials.models.registry import parse_spec
        from core.tabulate import tabulate

        model = parse_spec(self.material)
        return tabulate(model.eval, self.plan.grid, name=self.material)

    def events(self, worker: Any) -> Iterator[ScanEvent]:
        yield ScanEvent("log", f"demo: tabulating {self.material} on {self.plan.grid}…")
        truth = self.truth()
        rng = np.random.default_rng(self.seed)
        measured = sample(truth, self.plan, noise=self.noise, rng=rng)
        flat = measured.values.reshape(3, -1)
        bins = np.unique(self.plan.bins)
        _, i_td, _ = self.plan.grid.unravel(bins)
        groups = [bins[i_td == k] for k in np.unique(i_td)]
        total = len(groups)
        yield ScanEvent("log", f"demo: {bins.size:,} bins in {total} arm angles", total=total)
        for done, group in enumerate(groups, start=1):
            td = self.plan.grid.theta_d_edges()[self.plan.grid.unravel(group[:1])[1][0]]
            angle = float(np.degrees(2 * td))
            yield ScanEvent("moved", f"arm at {angle:.1f}°", done - 1, total, arm_angle=angle)
            if self.pace_s > 0:
                worker.sleep(self.pace_s)  # ends at once on abort
            yield ScanEvent(
                "binned",
                f"{group.size} bins at arm {angle:.1f}°",
                done,
                total,
                arm_angle=angle,
                bins=group,
                values=flat[:, group].copy(),
            )
        yield ScanEvent("finished", "demo scan complete", total, total)
