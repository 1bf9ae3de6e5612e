"""Facts about a table, as ``brdflab info`` prints them and the export report shows them."""

from __future__ import annotations

from typing import Any

from core.brdf import TabulatedBrdf


def summarize(brdf: TabulatedBrdf) -> dict[str, Any]:
    """Dimensions, bins measured and physically valid, value ranges and mean colour.

    Parameters
    ----------
    brdf : TabulatedBrdf

    Returns
    -------
    dict
        JSON-able: ``name``, ``dims`` (n_θh, n_θd, n_φd), ``bins`` (per channel),
        ``valid_bins`` (both directions above the horizon, ``Grid.valid``),
        ``measured_bins`` (finite in every channel), ``measured_valid_bins``, and ``min``,
        ``max``, ``mean`` per channel (R, G, B) in 1/sr over the measured valid bins, each
        ``None`` when there are none.
    """
    valid = brdf.grid.valid
    measured = brdf.measured()
    use = valid & measured
    vals = brdf.values[:, use]
    finite_any = vals.size > 0
    return {
        "name": brdf.name,
        "dims": list(brdf.grid.shape),
        "bins": brdf.grid.size,
        "valid_bins": int(valid.sum()),
        "measured_bins": int(measured.sum()),
        "measured_valid_bins": int(use.sum()),
        "min": vals.min(axis=1).tolist() if finite_any else None,
        "max": vals.max(axis=1).tolist() if finite_any else None,
        "mean": vals.mean(axis=1).tolist() if finite_any else None,
    }
