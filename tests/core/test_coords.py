"""Half/diff coordinates against a transcription of MERL's reference reader."""

from __future__ import annotations

import numpy as np
import pytest

from core.coords import cosines, from_half_diff, half_diff
from core.grid import MERL_GRID

from . import reference_reader as ref
from .lookup_sets import SETS, angle_sets, numpy_vectors, reader_indices, reader_vectors


def random_hemisphere(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_half_diff_matches_reference_reader(rng):
    wi, wo = random_hemisphere(rng, 500), random_hemisphere(rng, 500)
    want = np.array(
        [ref.half_diff_of_vectors(list(a), list(b)) for a, b in zip(wi, wo, strict=True)]
    )
    np.testing.assert_allclose(np.stack(half_diff(wi, wo), axis=1), want, atol=1e-12)
    # With the C library's trigonometry the arithmetic is the reader's, bit for bit.
    assert np.array_equal(np.stack(half_diff(wi, wo, libm=True), axis=1), want)


@pytest.mark.parametrize("name", SETS)
def test_half_diff_of_the_readers_vectors_is_the_reader_from_angles(name):
    """The reader takes angles; core takes the vectors it builds from them. Both paths agree
    bit for bit: the half vector is their sum as given, not a sum of normalised copies."""
    angles = angle_sets(np.random.default_rng(7), 1500)[name]
    wi, wo = reader_vectors(angles)
    want = np.array([ref.std_coords_to_half_diff_coords(*a) for a in angles])
    assert np.array_equal(np.stack(half_diff(wi, wo, libm=True), axis=1), want)


def test_bin_index_matches_reference_reader(rng):
    wi, wo = random_hemisphere(rng, 2000), random_hemisphere(rng, 2000)
    th, _, td, pd = half_diff(wi, wo)
    want = [ref.lookup_index(a, b) for a, b in zip(wi, wo, strict=True)]
    assert np.array_equal(MERL_GRID.flat_index(*MERL_GRID.index(th, td, pd)), want)
    assert np.array_equal(MERL_GRID.lookup_index(wi, wo), want)


@pytest.mark.parametrize("name", SETS)
def test_lookup_index_is_the_readers_on_structured_sets(name):
    """In-plane pairs (φd on the 0/179 edge), mirror pairs (θh = 0) and whole-degree angles sit
    on bin edges, where any rounding unlike the reader's reads the neighbouring bin."""
    angles = angle_sets(np.random.default_rng(11), 3000)[name]
    want = reader_indices(angles)
    assert np.array_equal(MERL_GRID.lookup_index(*reader_vectors(angles)), want)
    # Vectors a caller builds with numpy: the same wherever numpy's sin/cos round as libm's.
    got = MERL_GRID.lookup_index(*numpy_vectors(angles))
    assert np.mean(got != want) <= 0.001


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


def test_accepts_single_vectors_and_unnormalised(rng):
    th, _ph, td, _pd = half_diff([0.0, 0.0, 2.0], [0.0, 0.0, 5.0])
    assert th.shape == (1,)
    assert th[0] == pytest.approx(0.0) and td[0] == pytest.approx(0.0)
    # Directions far from unit length are normalised first, so the half vector still bisects.
    wi, wo = random_hemisphere(rng, 200), random_hemisphere(rng, 200)
    scaled = half_diff(2.0 * wi, rng.uniform(0.1, 5.0, (200, 1)) * wo)
    for a, b in zip(scaled, half_diff(wi, wo), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
