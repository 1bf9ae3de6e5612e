"""Pull-push fills a sparse grid: exact on constants, faithful on smooth functions."""

from __future__ import annotations

import numpy as np

from core.reconstruction.pullpush import pull_push


def test_constant_is_reproduced_everywhere(rng):
    w = (rng.uniform(size=(15, 17, 32)) < 0.02).astype(float)
    out = pull_push(np.full((3, 15, 17, 32), 0.7), w)
    np.testing.assert_allclose(out, 0.7, rtol=1e-12)


def test_measured_cells_keep_their_values(rng):
    v = rng.uniform(size=(2, 16, 16, 32))
    w = (rng.uniform(size=(16, 16, 32)) < 0.1).astype(float)
    out = pull_push(v, w)
    np.testing.assert_array_equal(out[:, w == 1], v[:, w == 1])


def test_smooth_function_from_five_percent_of_cells(rng):
    i, j, k = np.meshgrid(*(np.linspace(0, 1, n) for n in (32, 32, 64)), indexing="ij")
    f = 1.0 + 0.5 * np.sin(2 * i) * np.cos(3 * j) + 0.2 * np.cos(2 * np.pi * k)
    w = (rng.uniform(size=f.shape) < 0.05).astype(float)
    out = pull_push(f, w)
    err = np.linalg.norm(out - f) / np.linalg.norm(f)
    assert err < 0.02
    # Far better than filling the holes with the mean of the samples.
    naive = np.where(w > 0, f, f[w > 0].mean())
    assert err < 0.5 * np.linalg.norm(naive - f) / np.linalg.norm(f)


def test_periodic_axis_wraps():
    f = np.zeros((4, 4, 16))
    w = np.zeros((4, 4, 16))
    f[:, :, 0], w[:, :, 0] = 1.0, 1.0
    out = pull_push(f, w, periodic=(False, False, True))
    flat = pull_push(f, w, periodic=(False, False, False))
    # The last φd cell neighbours the first only when φd wraps.
    assert out[0, 0, -1] > 0.25
    assert flat[0, 0, -1] < 0.05


def test_extrapolation_continues_a_rise_to_the_edge(rng):
    # A ramp sampled only away from the last cells of a non-periodic axis.
    f = np.broadcast_to(np.linspace(0.0, 1.0, 32)[None, :, None], (16, 32, 16)).copy()
    w = (rng.uniform(size=f.shape) < 0.1).astype(float)
    w[:, 24:, :] = 0.0
    edge = np.s_[:, 28:, :]
    ext = pull_push(f, w, extrapolate=True, passes=0)
    clamp = pull_push(f, w, extrapolate=False, passes=0)
    assert np.abs(ext[edge] - f[edge]).mean() < 0.75 * np.abs(clamp[edge] - f[edge]).mean()


def test_residual_passes_sharpen_a_peak(rng):
    i, j, k = np.meshgrid(*(np.arange(n) for n in (32, 32, 32)), indexing="ij")
    f = 0.1 + np.exp(-((i - 10.0) ** 2 + (j - 16.0) ** 2 + (k - 16.0) ** 2) / 18.0)
    w = (rng.uniform(size=f.shape) < 0.05).astype(float)
    errs = [np.linalg.norm(pull_push(f, w, passes=p) - f) for p in (0, 4)]
    assert errs[1] < 0.8 * errs[0]
    # Still exact at the samples and for constants.
    out = pull_push(f, w, passes=4)
    np.testing.assert_array_equal(out[w == 1], f[w == 1])
    np.testing.assert_allclose(pull_push(np.full(f.shape, 0.3), w, passes=4), 0.3, rtol=1e-12)
