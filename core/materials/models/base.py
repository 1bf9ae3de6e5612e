"""What every analytic material provides."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Material(ABC):
    """An analytic isotropic BRDF.

    Subclasses implement :meth:`_eval` for directions both above the horizon;
    :meth:`eval` handles shapes and returns zero below the horizon.
    """

    #: Short model name used by ``brdflab synth`` (``"lambert"``, ``"ggx"``, ...).
    model: str = ""

    def __init__(self, name: str = "") -> None:
        self.name = name or self.model

    def eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """BRDF values.

        Parameters
        ----------
        wi, wo : ndarray, shape (N, 3)
            Unit directions in the local frame (z = normal).

        Returns
        -------
        ndarray, shape (N, 3)
            RGB BRDF in 1/sr, zero where either direction is at or below the horizon.
        """
        wi = np.atleast_2d(np.asarray(wi, dtype=np.float64))
        wo = np.atleast_2d(np.asarray(wo, dtype=np.float64))
        out = np.zeros((wi.shape[0], 3))
        up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
        if up.any():
            out[up] = self._eval(wi[up], wo[up])
        return out

    @abstractmethod
    def _eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """(N, 3) values for directions (N, 3) strictly above the horizon."""

    def params(self) -> dict:
        """The parameters that define this material (JSON-able)."""
        return {}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"
