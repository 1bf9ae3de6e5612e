"""Half/diff coordinates against a transcription of MERL's reference reader."""

from __future__ import annotations

import numpy as np
import pytest

from core.coords import cosines, from_half_diff, half_diff
from core.grid import MERL_GRID

from .reference_reader import lookup_index, std_coords_to_half_diff_coords


def random_hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_half_diff_matches_reference_reader(rng):
    wi, wo = random_hemisphere(rng, 500), random_hemisphere(rng, 500)
    got = np.stack(half_diff(wi, wo), axis=1)
    want = np.array([std_coords_to_half_diff_coords(a, b) for a, b in zip(wi, wo, strict=True)])
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_bin_index_matches_reference_reader(rng):
    wi, wo = random_hemisphere(rng, 2000), random_hemisphere(rng, 2000)
    th, _, td, pd = half_diff(wi, wo)
    got = MERL_GRID.flat_index(*MERL_GRID.index(th, td, pd))
    want = [lookup_index(a, b) for a, b in zip(wi, wo, strict=True)]
    assert np.array_equal(got, want)


def test_round_trip_angles(rng):
    n = 10_000
    th = rng.uniform(0.01, np.pi / 2, n)
    td = rng.uniform(0.01, np.pi / 2, n)
    pd = rng.uniform(-np.pi + 0.01, np.pi - 0.01, n)
    ph = rng.uniform(-np.pi + 0.01, np.pi - 0.01, n)
    wi, wo = from_half_diff(th, td, pd, ph)
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1.0, atol=1e-12)
    th2, ph2, td2, pd2 = half_diff(wi, wo)
    for a, b in ((th2, th), (td2, td), (ph2, ph), (pd2, pd)):
        np.testing.assert_allclose(a, b, atol=1e-7)


def test_round_trip_directions(rng):
    wi, wo = random_hemisphere(rng, 5000), random_hemisphere(rng, 5000)
    th, ph, td, pd = half_diff(wi, wo)
    wi2, wo2 = from_half_diff(th, td, pd, ph)
    np.testing.assert_allclose(wi2, wi, atol=1e-9)
    np.testing.assert_allclose(wo2, wo, atol=1e-9)


def test_half_vector_bisects_and_swap_is_phi_d_plus_pi(rng):
    wi, wo = random_hemisphere(rng, 1000), random_hemisphere(rng, 1000)
    th, _ph, td, pd = half_diff(wi, wo)
    th_s, _ph_s, td_s, pd_s = half_diff(wo, wi)
    # Reciprocity in these coordinates: swapping wi and wo is φd → φd + π.
    np.testing.assert_allclose(th_s, th, atol=1e-12)
    np.testing.assert_allclose(td_s, td, atol=1e-9)
    np.testing.assert_allclose(np.cos(pd_s), -np.cos(pd), atol=1e-7)
    idx = MERL_GRID.phi_d_index
    agree = np.mean(idx(pd_s) == idx(pd))
    assert agree > 0.99  # the same bin after folding, but for bin-edge rounding


def test_cosines_match_directions(rng):
    th = rng.uniform(0, np.pi / 2, 1000)
    td = rng.uniform(0, np.pi / 2, 1000)
    pd = rng.uniform(0, np.pi, 1000)
    wi, wo = from_half_diff(th, td, pd)
    ci, co = cosines(th, td, pd)
    np.testing.assert_allclose(ci, wi[:, 2], atol=1e-12)
    np.testing.assert_allclose(co, wo[:, 2], atol=1e-12)


def test_specular_configuration():
    # Mirror directions: half vector is the normal, θh = 0 and θd = θi.
    theta = np.deg2rad(35.0)
    wi = np.array([[np.sin(theta), 0.0, np.cos(theta)]])
    wo = np.array([[-np.sin(theta), 0.0, np.cos(theta)]])
    th, _, td, _ = half_diff(wi, wo)
    assert th[0] == pytest.approx(0.0, abs=1e-8)
    assert td[0] == pytest.approx(theta)


def test_accepts_single_vectors_and_unnormalised():
    th, _ph, td, _pd = half_diff([0.0, 0.0, 2.0], [0.0, 0.0, 5.0])
    assert th.shape == (1,)
    assert th[0] == pytest.approx(0.0) and td[0] == pytest.approx(0.0)
