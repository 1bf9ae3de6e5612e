"""The progress event of core's long procedures (the scan, the calibration)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Progress:
    """Steps done out of the total, what happens next, and the time so far and left.

    Attributes
    ----------
    done, total : int
        Steps finished (arm angles, calibration views) and planned.
    message : str
        What happens next, for a status line ("" when the step count says it all).
    elapsed_s, eta_s : float or None
        Seconds since the procedure started and the estimate of those left (None: unknown).
    """

    done: int
    total: int
    message: str = ""
    elapsed_s: float | None = None
    eta_s: float | None = None
