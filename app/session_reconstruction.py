"""Reconstructing a session: one use case for the command line and the GUI.

:func:`reconstruct_session` reconstructs a session's measured table and keeps the result in the
session (``reconstructions/<method>.binary``) with what made it beside it (``<method>.json``:
method, plan, corpus, counts, a hash of the file), so that ``brdflab export`` and the GUI's Export
page name the plan and corpus actually used. ``brdflab reconstruct`` and the Reconstruct page both
call it.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core import merl
from core.acquisition.binning import BAYER
from core.acquisition.pixel_view import what_pixels_see
from core.acquisition.session import Session, measured_table
from core.atomic import atomic_write
from core.brdf import TabulatedBrdf
from core.errors import ConfigError
from core.output.export import provenance_path
from core.planning.footprint import footprint_theta_h, recorded_factor
from core.planning.photo_plan import is_photo_plan
from core.plans import Plan
from core.reconstruction.footprint_fit import NAME as FOOTPRINT_FIT
from core.reconstruction.reconstruct import reconstruct

from . import missing_bins


@dataclass(frozen=True)
class SessionReconstruction:
    """A reconstruction kept in its session.

    Attributes
    ----------
    result : TabulatedBrdf
        The whole table (NaN only at bins no valid direction pair reaches).
    data : bytes
        ``result`` as a MERL ``.binary`` file (written to ``kept``; write it elsewhere as is).
    kept : Path
        ``SESSION/reconstructions/<method>.binary``.
    provenance : dict
        What ``kept``'s ``.json`` sidecar holds.
    measured_bins : int
        Bins with a value in any channel.
    seconds : float
        Time the method took.
    """

    result: TabulatedBrdf
    data: bytes
    kept: Path
    provenance: dict[str, Any]
    measured_bins: int
    seconds: float


def session_cfa(session: Session) -> str | None:
    """The Bayer pattern of the session's camera: its binning's, else its rig file's
    (``bayer``, for sessions from before the binning recorded it)."""
    if session.options.cfa is not None:
        return session.options.cfa
    camera = session.info.get("rig", {}).get("roles", {}).get("camera", {})
    cfa = camera.get("bayer") if isinstance(camera, dict) else None
    return cfa if cfa in BAYER else None


def reconstruct_session(
    session: Session,
    method: str,
    *,
    plan: Plan | None = None,
    corpus: Any = None,
    measured: TabulatedBrdf | None = None,
) -> SessionReconstruction:
    """Reconstruct ``session`` with ``method`` and keep the result, with its provenance, in it.

    Parameters
    ----------
    session : Session
    method : str
        A name of :data:`core.reconstruction.reconstruct.METHODS`.
    plan : Plan, keyword-only
        Default the session's own; another plan must be on the session's grid.
    corpus : Corpus, keyword-only
        For the methods that combine corpus tables.
    measured : TabulatedBrdf, keyword-only
        The session's measured table when the caller has it already (default: computed,
        :func:`core.acquisition.session.measured_table`).

    Raises
    ------
    ConfigError
        A plan on another grid, a session with nothing measured, or what the method refuses.
    """
    plan = session.plan if plan is None else plan
    if plan.grid != session.grid:
        raise ConfigError(
            f"plan {plan.name} is on a {plan.grid} grid, the session on {session.grid}"
        )
    measured = measured_table(session) if measured is None else measured
    n_bins = int(np.sum(np.any(np.isfinite(measured.values), axis=0)))
    if n_bins == 0:
        raise ConfigError(f"{session.folder}: no measured bins yet (scan first)")
    # Methods that weigh a bin by its samples (footprint-fit, pull-push) take them; the rest
    # ignore them.
    options = {"counts": np.bincount(session.all_samples().bins, minlength=session.grid.size)}
    if method == FOOTPRINT_FIT:  # its rows are what the pixels saw of each table
        angles = [session.angles_deg[i] for i in sorted(session.finished())]
        options |= what_pixels_see(
            session.bench, session.grid, angles, options=session.options, cfa=session_cfa(session)
        )
        if is_photo_plan(plan):  # the footprint of the rig that measured, its light included
            theta = footprint_theta_h(session.bench, factor=recorded_factor(plan.meta))
            options["footprint_theta_h_deg"] = math.degrees(theta)
    started = time.perf_counter()
    result = reconstruct(method, measured, plan=plan, corpus=corpus, **options)
    seconds = time.perf_counter() - started
    data = merl.encode(result)  # one encoding for the files and the hash
    kept = atomic_write(session.reconstruction_path(method), data)
    made = {
        "method": method,
        "plan": f"{plan.name} ({plan.method}), {np.unique(plan.bins).size:,} bins",
        "corpus": str(Path(corpus.path).resolve()) if corpus is not None else None,
        "corpus_identity": corpus.identity if corpus is not None else None,
        "measured_bins": n_bins,
        "session_state": session.state,
        "negatives_clipped": result.meta.get("negatives_clipped", 0),
        **missing_bins.counts(result),
        "when": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "sha256": hashlib.sha256(data).hexdigest(),  # a later file of that name is not this one
    }
    atomic_write(provenance_path(kept), (json.dumps(made, indent=1) + "\n").encode())
    return SessionReconstruction(result, data, Path(kept), made, n_bins, seconds)
