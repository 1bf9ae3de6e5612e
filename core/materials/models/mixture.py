"""Weighted sums of materials."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from core.errors import ConfigError
from core.materials.models.base import Material
from core.materials.models.params import jsonable, rgb


class Mixture(Material):
    """``f = Σ wₖ fₖ``, per-channel weights ``wₖ >= 0``.

    Reciprocal and isotropic when every component is. With ``Σ wₖ <= 1`` per channel and
    energy-conserving components the mixture conserves energy too (the albedo is the same
    weighted sum).

    Parameters
    ----------
    components : sequence of (weight, Material)
        Weight a float or 3 floats (R, G, B), each >= 0.
    name : str, keyword-only
    """

    model = "mixture"

    def __init__(self, components: Sequence[tuple[object, Material]], *, name: str = "") -> None:
        super().__init__(name)
        if not components:
            raise ConfigError("a mixture needs at least one component")
        self.components: list[tuple[np.ndarray, Material]] = []
        for i, (weight, material) in enumerate(components):
            if not isinstance(material, Material):
                raise ConfigError(f"mixture component {i} is not a material: {material!r}")
            self.components.append((rgb(weight, f"weight of component {i}"), material))

    def _eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        out = np.zeros((wi.shape[0], 3))
        for weight, material in self.components:
            out += weight * material._eval(wi, wo)
        return out

    def params(self) -> dict:
        return {
            "components": [
                {"weight": jsonable(w), "model": m.model, "params": m.params()}
                for w, m in self.components
            ]
        }
