"""A raw sensor: Bayer colour filter, photon shot noise, read noise, black and white level.

The simulated camera turns linear signal (fraction of the sensor's range, before noise)
into the integer DN a real sensor would record, so that the HDR merge downstream meets the
same statistics as with a real camera: Poisson electrons with ``gain`` electrons per DN,
Gaussian read noise, an offset black level, and clipping at the white level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dng import CFA_PATTERNS


def cfa_colours(pattern: str, height: int, width: int) -> np.ndarray:
    """Colour index (0 R, 1 G, 2 B) of every photosite, shape (height, width), int8."""
    block = np.array(CFA_PATTERNS[pattern], dtype=np.int8).reshape(2, 2)
    return np.tile(block, ((height + 1) // 2, (width + 1) // 2))[:height, :width]


def mosaic(pixels: np.ndarray, values: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """Scatter RGB values at some pixels into a single-channel CFA image, zero elsewhere.

    Parameters
    ----------
    pixels : ndarray, shape (N, 2), int
        ``(col, row)``.
    values : ndarray, shape (N, 3)
    colours : ndarray, shape (H, W)
        From :func:`cfa_colours`.

    Returns
    -------
    ndarray, shape (H, W), float64
    """
    image = np.zeros(colours.shape)
    cols, rows = pixels[:, 0], pixels[:, 1]
    image[rows, cols] = values[np.arange(len(pixels)), colours[rows, cols]]
    return image


@dataclass(frozen=True)
class SensorModel:
    """Noise and levels of a raw sensor.

    Attributes
    ----------
    black_level : int
        DN of no light.
    white_level : int
        Saturation DN (16383 for 14 bits).
    gain_e_per_dn : float
        Electrons per DN; shot noise variance in DN² is ``signal_dn / gain``.
    read_noise_e : float
        Standard deviation of the read noise in electrons.
    """

    black_level: int = 512
    white_level: int = 16383
    gain_e_per_dn: float = 2.0
    read_noise_e: float = 3.0

    def __post_init__(self) -> None:
        if not 0 <= self.black_level < self.white_level <= 65535:
            raise ValueError(
                f"need 0 <= black_level < white_level <= 65535, got {self.black_level}, "
                f"{self.white_level}"
            )
        if self.gain_e_per_dn <= 0 or self.read_noise_e < 0:
            raise ValueError("gain must be positive and read noise not negative")

    @property
    def range_dn(self) -> int:
        """DN from black to white."""
        return self.white_level - self.black_level

    def expose(self, linear: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Raw DN for an expected linear signal.

        Parameters
        ----------
        linear : ndarray, shape (H, W)
            Expected signal as a fraction of the range (1 = white level), ≥ 0; values
            above 1 saturate.
        rng : numpy.random.Generator
            Source of the noise (seed it for reproducible frames).

        Returns
        -------
        ndarray, shape (H, W), uint16
            ``black + Poisson(e)/gain + N(0, read/gain)``, rounded, clipped to
            ``[0, white_level]``.
        """
        # Beyond twice full scale the result saturates anyway; capping keeps Poisson finite.
        electrons = np.clip(linear, 0.0, 2.0) * (self.range_dn * self.gain_e_per_dn)
        signal = rng.poisson(electrons).astype(np.float64)
        if self.read_noise_e > 0:
            signal += rng.normal(0.0, self.read_noise_e, size=signal.shape)
        dn = np.rint(signal / self.gain_e_per_dn) + self.black_level
        return np.clip(dn, 0, self.white_level).astype(np.uint16)
