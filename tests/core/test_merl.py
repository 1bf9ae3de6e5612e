"""MERL .binary read/write: layout, scaling, round trips, and refusing bad files."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from core import merl
from core.brdf import TabulatedBrdf
from core.errors import FormatError
from core.grid import MERL_GRID, Grid

from .reference_reader import lookup_index


def write_raw(path, dims, body: np.ndarray) -> None:
    path.write_bytes(struct.pack("<3i", *dims) + body.astype("<f8").tobytes())


@pytest.fixture
def small_file(tmp_path, small_grid, rng):
    body = rng.uniform(0.0, 3000.0, (3, *small_grid.shape))
    body[:, 0, 0, 0] = -1.0
    path = tmp_path / "small.binary"
    write_raw(path, small_grid.shape, body)
    return path, body


def test_load_scales_channels_and_marks_missing(small_file, small_grid):
    path, body = small_file
    b = merl.load(path)
    assert b.values.dtype == np.float64
    assert b.values.shape == (3, *small_grid.shape)
    assert b.grid == small_grid and b.name == "small"
    assert np.isnan(b.values[:, 0, 0, 0]).all()
    for c, scale in enumerate((1 / 1500, 1.15 / 1500, 1.66 / 1500)):
        np.testing.assert_array_equal(b.values[c, 1:], body[c, 1:] * scale)


def test_save_load_is_byte_identical(small_file, tmp_path):
    path, _ = small_file
    out = tmp_path / "copy.binary"
    merl.save(merl.load(path), out)
    assert out.read_bytes() == path.read_bytes()


def test_save_of_values_writes_file_units_and_minus_one(tmp_path, small_grid, rng):
    values = rng.uniform(0, 2, (3, *small_grid.shape))
    values[1, 2, 3, 4] = np.nan
    path = merl.save(TabulatedBrdf(values, name="x"), tmp_path / "x.binary")
    raw = np.frombuffer(path.read_bytes(), "<f8", offset=12).reshape(3, *small_grid.shape)
    assert struct.unpack("<3i", path.read_bytes()[:12]) == small_grid.shape
    assert raw[1, 2, 3, 4] == -1.0
    np.testing.assert_allclose(raw[0], values[0] * 1500, rtol=1e-15)
    np.testing.assert_allclose(raw[2], values[2] * 1500 / 1.66, rtol=1e-15)
    back = merl.load(path)
    np.testing.assert_allclose(back.values, values, rtol=1e-15)
    assert np.isnan(back.values[1, 2, 3, 4]) and not np.isnan(back.values[0, 2, 3, 4])


def test_full_size_file_is_34992012_bytes(tmp_path):
    values = np.full((3, *MERL_GRID.shape), 0.1)
    path = merl.save(TabulatedBrdf(values), tmp_path / "full.binary")
    assert path.stat().st_size == 34_992_012


def test_eval_matches_reference_reader_lookup(small_file, rng):
    # A MERL-size table whose value is its own flat index makes the lookup visible.
    values = np.broadcast_to(np.arange(MERL_GRID.size, dtype=float), (3, MERL_GRID.size))
    b = TabulatedBrdf(values.reshape(3, *MERL_GRID.shape))
    v = rng.normal(size=(2, 400, 3))
    v[..., 2] = np.abs(v[..., 2])
    wi, wo = v / np.linalg.norm(v, axis=2, keepdims=True)
    got = b.eval(wi, wo)
    assert got.shape == (400, 3)
    want = [lookup_index(a, c) for a, c in zip(wi, wo, strict=True)]
    assert np.array_equal(got[:, 0], want)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d[:-8], "truncated"),
        (lambda d: d + b"\0" * 5, "5 trailing bytes"),
        (lambda d: d[:7], "truncated header"),
        (lambda d: struct.pack("<3i", 90, 90, 360) + d[12:], "truncated"),
        (lambda d: struct.pack("<3i", 0, 16, 32) + d[12:], "implausible dimensions"),
    ],
)
def test_bad_files_give_one_line_error_naming_file(small_file, tmp_path, mutate, message):
    path, _ = small_file
    bad = tmp_path / "bad.binary"
    bad.write_bytes(mutate(path.read_bytes()))
    with pytest.raises(FormatError, match=message) as err:
        merl.load(bad)
    text = str(err.value)
    assert "\n" not in text and str(bad) in text


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_refused(tmp_path, small_grid, value):
    body = np.ones((3, *small_grid.shape))
    body[2, 1, 2, 3] = value
    path = tmp_path / "nan.binary"
    write_raw(path, small_grid.shape, body)
    with pytest.raises(
        FormatError, match=r"1 NaN or infinite values \(first at channel 2, bin \(1, 2, 3\)\)"
    ):
        merl.load(path)


def test_missing_file_and_merl_dims_requirement(tmp_path, small_file):
    with pytest.raises(FormatError, match="no such file"):
        merl.load(tmp_path / "nope.binary")
    with pytest.raises(FormatError, match="not MERL's"):
        merl.load(small_file[0], require_merl_dims=True)


def test_save_is_atomic_and_reports_missing_folder(tmp_path, small_grid):
    b = TabulatedBrdf(np.ones((3, *small_grid.shape)))
    with pytest.raises(FormatError, match="does not exist"):
        merl.save(b, tmp_path / "no" / "such.binary")
    merl.save(b, tmp_path / "a.binary")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.binary"]


def test_values_are_read_only_and_with_values_drops_file_body(small_file, tmp_path):
    b = merl.load(small_file[0])
    with pytest.raises(ValueError):
        b.values[0, 0, 0, 0] = 1.0
    doubled = b.with_values(np.nan_to_num(b.values, nan=0.0) * 2)
    out = merl.save(doubled, tmp_path / "d.binary")
    back = merl.load(out)
    np.testing.assert_allclose(back.values[:, 1:], b.values[:, 1:] * 2, rtol=1e-15)


def test_grid_follows_values_shape():
    b = TabulatedBrdf(np.zeros((3, 4, 5, 6)))
    assert b.grid == Grid(4, 5, 6)
    with pytest.raises(ValueError, match="shape"):
        TabulatedBrdf(np.zeros((4, 5, 6)))
