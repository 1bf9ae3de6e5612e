"""Radiometric calibration: the per-channel scale from HDR signal to BRDF units.

A pixel of the HDR image holds ``L`` in signal per second. With the light's irradiance ``E = cos θi
/ d²`` for unit intensity (:func:`core.acquisition.bench.light_terms`), the BRDF value is ``f = L /
(E·k)``, where ``k`` (per channel) lumps together the light's intensity and colour, the lens and the
sensor. A white reference sphere of known albedo ρ (Lambertian, ``f = ρ/π``) photographed on the
same bench gives ``k = L_ref / (ρ/π · E)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.errors import FormatError


@dataclass(frozen=True)
class RadiometricScale:
    """What turns HDR radiance into BRDF values, besides the geometry.

    Attributes
    ----------
    scale : ndarray, shape (3,)
        ``k`` per channel (R, G, B): signal per second per unit BRDF per unit irradiance.
    reference_albedo : float
        ρ of the white reference the scale was measured with.
    residuals : dict
        Spread of the per-pixel estimates (relative), and anything a calibration step
        wants to report.
    """

    scale: np.ndarray
    reference_albedo: float = 0.99
    residuals: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        scale = np.asarray(self.scale, dtype=np.float64)
        if scale.shape != (3,) or not np.all(np.isfinite(scale) & (scale > 0)):
            raise ValueError(f"radiometric scale must be 3 positive numbers, got {self.scale!r}")
        scale.setflags(write=False)
        object.__setattr__(self, "scale", scale)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data (for ``session.json``)."""
        return {
            "scale": [float(v) for v in self.scale],
            "reference_albedo": float(self.reference_albedo),
            "residuals": dict(self.residuals),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "calibration") -> RadiometricScale:
        """Inverse of :meth:`to_dict`; a FormatError names what is wrong."""
        try:
            return cls(
                np.asarray(data["scale"], dtype=np.float64),
                float(data.get("reference_albedo", 0.99)),
                dict(data.get("residuals", {})),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise FormatError(f"{where}: bad radiometric calibration ({err})") from None


def scale_from_reference(
    radiance: np.ndarray,
    irradiance: np.ndarray,
    *,
    albedo: float,
    min_irradiance_fraction: float = 0.3,
) -> RadiometricScale:
    """The scale ``k`` from the white reference's pixels.

    Parameters
    ----------
    radiance : ndarray, shape (N, 3)
        HDR signal per second at N pixels of the reference sphere (NaN: saturated).
    irradiance : ndarray, shape (N,)
        ``cos θi / d²`` at those pixels for unit intensity (1/mm²).
    albedo : float, keyword-only
        ρ of the reference (Lambertian, f = ρ/π).
    min_irradiance_fraction : float, keyword-only
        Use only pixels lit at least this fraction of the brightest: grazing pixels carry
        the outline's partial coverage and the largest relative noise.

    Returns
    -------
    RadiometricScale
        ``scale`` is the per-channel median of ``L / (ρ/π·E)``; ``residuals`` holds its
        relative spread (MAD/median) and the number of pixels used.
    """
    radiance = np.asarray(radiance, dtype=np.float64)
    irradiance = np.asarray(irradiance, dtype=np.float64)
    use = irradiance >= min_irradiance_fraction * float(np.max(irradiance, initial=0.0))
    use &= irradiance > 0
    use &= np.all(np.isfinite(radiance), axis=1)
    if use.sum() < 10:
        raise FormatError("white reference: fewer than 10 usable pixels; is it in view and lit?")
    k = radiance[use] / (albedo / np.pi * irradiance[use, None])
    med = np.median(k, axis=0)
    mad = np.median(np.abs(k - med), axis=0) / med
    return RadiometricScale(
        med,
        float(albedo),
        {"relative_mad": [float(v) for v in mad], "pixels": int(use.sum())},
    )
