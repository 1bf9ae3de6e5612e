"""Tabulated isotropic BRDFs on a half/diff grid."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.coords import half_diff
from core.grid import Grid


@dataclass(eq=False)
class TabulatedBrdf:
    """An isotropic BRDF as a table over (θh, θd, φd).

    Parameters
    ----------
    values : ndarray, shape (3, n_th, n_td, n_pd)
        float64 BRDF values in 1/sr, channel-major (R, G, B) like MERL files;
        NaN where a bin is unmeasured. Stored read-only: derive a new table to change it.
    name : str
        A label (material name, file stem).
    meta : dict
        Free-form provenance (source file, model parameters, ...).
    """

    values: np.ndarray
    name: str = ""
    meta: dict = field(default_factory=dict)
    # The file's own float64 body when loaded from a MERL file; lets save() write it back
    # bit-exact, since value·scale/scale does not round-trip for every double.
    _file_body: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=np.float64)
        if values.ndim != 4 or values.shape[0] != 3:
            raise ValueError(
                f"BRDF values must have shape (3, n_th, n_td, n_pd), got {values.shape}"
            )
        if values.flags.writeable:
            # Freeze a private copy: the caller's array stays theirs, ours cannot drift.
            values = values.copy() if values is self.values else values
            values.setflags(write=False)
        self.values = values

    @property
    def grid(self) -> Grid:
        """The bin layout, from the shape of ``values``."""
        return Grid(*self.values.shape[1:])

    # -- lookups ---------------------------------------------------------------------------------

    def measured(self) -> np.ndarray:
        """Bool mask, shape (n_th, n_td, n_pd): bins with a value in every channel."""
        return np.all(np.isfinite(self.values), axis=0)

    def eval(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """Nearest-bin lookup exactly as MERL's reference reader does it (``Grid.lookup_index``).

        Parameters
        ----------
        wi, wo : ndarray, shape (N, 3)
            Unit directions in the local frame (z = normal).

        Returns
        -------
        ndarray, shape (N, 3)
            BRDF in 1/sr; NaN where the bin is unmeasured.
        """
        flat = self.grid.lookup_index(wi, wo)
        return self.values.reshape(3, -1)[:, flat].T

    def eval_trilinear(self, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """Trilinear interpolation between tabulation positions, for smooth renders.

        Positions follow the grid's lower-edge convention (``core.grid``); θh is
        interpolated in its square-root index space, φd wraps with period π
        (reciprocity). Unmeasured neighbours are left out and the weights renormalised.

        Parameters
        ----------
        wi, wo : ndarray, shape (N, 3)

        Returns
        -------
        ndarray, shape (N, 3), 1/sr; NaN where no neighbour is measured.
        """
        theta_h, _, theta_d, phi_d = half_diff(wi, wo)
        return self.eval_angles_trilinear(theta_h, theta_d, phi_d)

    def eval_angles_trilinear(
        self, theta_h: np.ndarray, theta_d: np.ndarray, phi_d: np.ndarray
    ) -> np.ndarray:
        """Trilinear lookup by angles (radians, shape (N,)); returns (N, 3)."""
        index, corner_weight = self.grid.trilinear_corners(theta_h, theta_d, phi_d)
        flat_values = self.values.reshape(3, -1)
        total = np.zeros((3, index.shape[1]))
        weight = np.zeros(index.shape[1])
        for idx, wgt in zip(index, corner_weight, strict=True):
            val = flat_values[:, idx]
            ok = np.all(np.isfinite(val), axis=0)
            wgt = np.where(ok, wgt, 0.0)
            total += np.where(ok, val, 0.0) * wgt
            weight += wgt
        with np.errstate(invalid="ignore", divide="ignore"):
            out = total / weight
        out[:, weight <= 0] = np.nan
        return out.T

    def with_values(self, values: np.ndarray, *, name: str | None = None, **meta) -> TabulatedBrdf:
        """A new table on the same grid with other values (the file body is not carried over)."""
        return TabulatedBrdf(
            values, name=self.name if name is None else name, meta={**self.meta, **meta}
        )
