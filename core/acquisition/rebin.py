"""Re-binning a session with another calibration, into a new session folder.

A session keeps every arm angle's merged HDR image (``hdr/aNNNN.exr``, named by its journal);
binning them again with another rig calibration (a better one, or a later one of the same rig) needs
no device. :func:`rebin` writes a **new** session folder: the same plan, arm angles, exposures, rig
and material notes, the new calibration, its own ``samples/`` (every bin each photo sees, whatever
the plan, as a scan keeps them), ``bins.npz`` and journal, and the EXRs hard-linked (or copied,
across filesystems). The original session is only read. The result is a session like any other:
``brdflab reconstruct`` takes it with any method.

Crash safety: everything is written into a hidden temporary sibling of the target, which is
renamed to the target only when complete; a crash leaves the target absent.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path

from core.acquisition.bench import Bench
from core.acquisition.binning import SphereGeometry, brdf_samples
from core.acquisition.calibration.files import RigCalibration, check_rig, read_calibration
from core.acquisition.hdr import binned_camera, read_exr
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.session import Session
from core.atomic import fsync_dir, fsync_file, staging_folder
from core.errors import BrdflabError


def _link_or_copy(src: Path, dst: Path) -> str:
    """Hard-link ``src`` to ``dst`` (same filesystem), else copy it; returns which."""
    try:
        os.link(src, dst)
        return "linked"
    except OSError:  # another filesystem (EXDEV), or one without hard links
        shutil.copy2(src, dst)
        fsync_file(dst)
        return "copied"


def rebin(
    session: Session | str | os.PathLike,
    calibration: RigCalibration | str | os.PathLike,
    *,
    out: str | os.PathLike,
    progress: Callable[[int, int], None] | None = None,
) -> Session:
    """Bin ``session``'s stored HDR frames again with ``calibration``, into ``out``.

    Parameters
    ----------
    session : Session or path
        The source session (only read); its journal's finished arm angles are re-binned.
    calibration : RigCalibration or path-like
        The calibration to bin with (same rig: another rig's is refused), or the
        ``calibration.json`` or session folder holding it
        (:func:`core.acquisition.calibration.files.read_calibration`).
        Its radiometric scale is used when it has one; otherwise the source session's.
    out : path-like, keyword-only
        The new session folder: must not exist (or be an empty folder).
    progress : callable, keyword-only
        Called as ``progress(done, total)`` after each arm angle.

    Returns
    -------
    Session
        The new session, opened from ``out``.

    Raises
    ------
    BrdflabError
        ``out`` exists (not empty) or lies inside the source; the source has no finished
        arm angle; the calibration is another rig's.
    FormatError
        A broken source session (a journal naming a missing or foreign EXR).
    """
    where = "calibration" if isinstance(calibration, RigCalibration) else str(calibration)
    calibration = read_calibration(calibration)
    src = session if isinstance(session, Session) else Session.open(session)
    target = Path(out)
    _check_target(src, target)
    rig_name = src.info.get("rig", {}).get("name")
    if rig_name:
        check_rig(calibration, str(rig_name), where=where)
    entries = sorted(src.finished().values(), key=lambda e: e["index"])
    if not entries:
        raise BrdflabError(f"{src.folder}: no finished arm angle to re-bin")
    cal = dataclasses.replace(calibration, radiometry=_radiometry(calibration, src))
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = staging_folder(target.parent, f".{target.name}.rebin-")
    try:
        new = _new_session(staging, src, cal)
        how = _rebin_angles(src, new, cal, entries, progress)
        new.rebuild_bins()
        finished = src.state == "finished" and len(entries) == len(src.angles_deg)
        new.update(state="finished" if finished else "paused", hdr_files=sorted(how))
        _move_into_place(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return Session.open(target)


def _check_target(src: Session, target: Path) -> None:
    """``target`` must be new (or an empty folder) and lie outside the source."""
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise BrdflabError(f"{target}: exists and is not an empty folder; pick a new one")
    root = src.folder.resolve()
    if target.resolve() == root or root in target.resolve().parents:
        raise BrdflabError(f"{target}: lies inside the source session {src.folder}")


def _radiometry(calibration: RigCalibration, src: Session) -> RadiometricScale:
    """The calibration's radiometric scale; without its own, the source session's."""
    radiometry = calibration.radiometry
    if radiometry is None or radiometry.residuals.get("uncalibrated"):
        radiometry = src.calibration or radiometry
    if radiometry is None:
        raise BrdflabError("neither the calibration nor the source session has a radiometric scale")
    return radiometry


def _new_session(staging: Path, src: Session, cal: RigCalibration) -> Session:
    """The new session in ``staging``: the source's plan, angles and notes, ``cal``."""
    new = Session.create(
        staging,
        bench=src.nominal_bench,
        plan=src.plan,
        angles_deg=src.angles_deg,
        exposures_s=src.exposures_s,
        calibration=cal,
        rig=src.info.get("rig", {}),
        material=src.info.get("material", {}),
        options=src.options,
    )
    new.update(
        rebinned_from={
            "session": str(src.folder),
            "calibration": src.info.get("calibration"),
            "when": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
    )
    return new


def _rebin_angles(
    src: Session,
    new: Session,
    cal: RigCalibration,
    entries: list[dict],
    progress: Callable[[int, int], None] | None,
) -> set[str]:
    """Bin each finished angle's EXR with ``cal`` into ``new``, journaled; link or copy the EXR.

    Returns how the EXRs came over (``"linked"``, ``"copied"``).
    """
    assert cal.radiometry is not None
    bench = cal.bench(src.nominal_bench)
    geometry = SphereGeometry(
        Bench(binned_camera(bench.camera), bench.sphere, bench.arm), options=src.options
    )
    hdr_dir = new.folder_of("hdr")
    how = set()
    for done, entry in enumerate(entries, start=1):
        exr = src._inside(entry["hdr"])
        radiance, _meta = read_exr(exr)
        actual = float(entry["actual_deg"])
        light = bench.arm.light_position(actual)
        samples = brdf_samples(radiance, geometry, light, new.grid, cal.radiometry)
        how.add(_link_or_copy(exr, hdr_dir / exr.name))
        samples_rel = new.write_samples(int(entry["index"]), samples, angle_deg=actual)
        new.append_journal(
            {
                **{k: v for k, v in entry.items() if k not in ("raw", "samples", "hdr")},
                "raw": [],
                "hdr": f"hdr/{exr.name}",
                "samples": samples_rel,
                "n_samples": len(samples.bins),
                "rebinned": True,
            }
        )
        if progress is not None:
            progress(done, len(entries))
    return how


def _move_into_place(staging: Path, target: Path) -> None:
    """fsync the staged session and rename it to ``target`` (replacing an empty folder)."""
    fsync_dir(staging / "hdr")
    fsync_dir(staging)
    if target.exists():
        target.rmdir()  # an empty folder the caller made: the rename replaces it
    staging.rename(target)
    fsync_dir(target.parent)
