"""Direction sets that lookups are checked on against the reference reader.

Random pairs rarely come near a bin edge; renderers and measurement dumps use structured sets
whose angles fall exactly on bin edges (φd = 0 or π, θh = 0, whole degrees), where a port that
rounds differently from ``BRDFRead.cpp`` reads the neighbouring bin.
"""

from __future__ import annotations

import numpy as np

from core.brdf import TabulatedBrdf

from . import reference_reader as ref

SETS = ("random", "in-plane", "mirror", "whole-degree")


def angle_sets(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """Named (n, 4) arrays of (θi, φi, θo, φo) in radians, both directions above the horizon.

    - ``random``: directions uniform on the hemisphere;
    - ``in-plane``: φo = φi or φi + π (the plane of incidence, half of each);
    - ``mirror``: θo = θi, φo = φi + π (θh = 0);
    - ``whole-degree``: every angle an integer number of degrees, θ in 0..89, φ in 0..359.
    """

    def theta(k):  # uniform by solid angle
        return np.arccos(rng.uniform(0.0, 1.0, k))

    def phi(k):
        return rng.uniform(0.0, 2 * np.pi, k)

    random = np.stack([theta(n), phi(n), theta(n), phi(n)], axis=1)
    ti, to, fi = theta(n), theta(n), phi(n)
    fo = np.where(rng.uniform(size=n) < 0.5, fi, fi + np.pi)
    in_plane = np.stack([ti, fi, to, fo], axis=1)
    ti, fi = rng.uniform(0.0, np.pi / 2, n), phi(n)
    mirror = np.stack([ti, fi, ti, fi + np.pi], axis=1)
    degrees = np.stack(
        [
            rng.integers(0, 90, n),
            rng.integers(0, 360, n),
            rng.integers(0, 90, n),
            rng.integers(0, 360, n),
        ],
        axis=1,
    )
    whole = np.radians(degrees.astype(np.float64))
    return {"random": random, "in-plane": in_plane, "mirror": mirror, "whole-degree": whole}


def reader_vectors(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wi, wo), (n, 3): the reader's own vectors of the angles (C library sin/cos)."""
    wi = np.array([ref.direction(t, p) for t, p in angles[:, :2]])
    wo = np.array([ref.direction(t, p) for t, p in angles[:, 2:]])
    return wi, wo


def numpy_vectors(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(wi, wo), (n, 3): the same vectors built with numpy, as a caller would."""

    def vec(theta, phi):
        s = np.sin(theta)
        return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=1)

    return vec(angles[:, 0], angles[:, 1]), vec(angles[:, 2], angles[:, 3])


def reader_indices(angles: np.ndarray) -> np.ndarray:
    """Flat bin index (within a channel) the reader reads for each row of angles."""
    return np.array([ref.lookup_index_angles(*row) for row in angles], dtype=np.intp)


def assert_reads_the_readers_bins(table: TabulatedBrdf, seed: int) -> None:
    """eval reads the bin BRDFRead.cpp reads, on random and structured direction sets."""
    sets = angle_sets(np.random.default_rng(seed), 2000)
    flat = table.values.reshape(3, -1)
    for name in SETS:
        want = flat[:, reader_indices(sets[name])].T
        got = table.eval(*reader_vectors(sets[name]))
        np.testing.assert_array_equal(got, want, err_msg=name)
        caller = table.eval(*numpy_vectors(sets[name]))  # vectors built with numpy
        same = (caller == want) | (np.isnan(caller) & np.isnan(want))
        assert np.mean(~same.all(axis=1)) <= 0.001, name
