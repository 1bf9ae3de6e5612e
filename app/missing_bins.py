"""What a reconstruction reports on the plan bins its solve had no value for (CLI and GUI)."""

from __future__ import annotations

from core.brdf import TabulatedBrdf


def counts(estimate: TabulatedBrdf) -> dict:
    """``plan_bins`` and ``plan_bins_missing`` of a solve from a plan's bins (cwb), else {}."""
    if "missing_bins" not in estimate.meta:
        return {}
    return {
        "plan_bins": int(estimate.meta["plan_bins"]),
        "plan_bins_missing": int(estimate.meta["missing_bins"]),
    }


def note(estimate: TabulatedBrdf, why: str = "were not measured") -> str | None:
    """A sentence on the missing plan bins, or None when the solve had them all."""
    gone = estimate.meta.get("missing_bins", 0)
    if not gone:
        return None
    total = estimate.meta["plan_bins"]
    how = estimate.meta.get("missing_fill", "interpolated")
    return (
        f"{gone:,} of {total:,} plan bins ({100 * gone / total:.3g} %) {why}; "
        f"the solve estimated them from the measured bins ({how})"
    )
