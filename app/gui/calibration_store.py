"""Rig calibrations on disk, for the Calibrate page (plain Python, run in workers).

A calibration file is :func:`core.acquisition.calibration.files.write_calibration`'s JSON (what
``brdflab scan --calibration CAL.json`` reads). An accepted calibration is written into its
calibration folder and the window's settings remember its path per rig name
(:func:`remembered_key`), so the next session on the same rig starts with it.
"""

from __future__ import annotations

from pathlib import Path

from core.acquisition.calibration.files import RigCalibration, read_calibration, write_calibration

#: The accepted calibration's file name inside its calibration folder.
ACCEPTED = "calibration.json"


def remembered_key(rig_name: str) -> str:
    """The settings key holding the path of ``rig_name``'s accepted calibration."""
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in rig_name)
    return f"calibration/{safe}"


def save_calibration(cal: RigCalibration, path: str | Path) -> Path:
    """Write ``cal`` (atomically), creating the folder. Returns the file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_calibration(path, cal)


def load_calibration(path: str | Path) -> RigCalibration:
    """A calibration file, or the rig calibration of a session folder (FormatError names
    what is wrong)."""
    return read_calibration(Path(path))
