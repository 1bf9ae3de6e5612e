"""Neural-BRDF networks: reading the shared zip and single .h5 files, decoding with numpy."""

from __future__ import annotations

import io
import zipfile

import h5py
import numpy as np
import pytest

from core.coords import from_half_diff, half_diff
from core.errors import ConfigError, FormatError
from core.grid import MERL_GRID, Grid
from core.materials import nbrdf

from .lookup_sets import assert_reads_the_readers_bins

PAPER = ("dark-red-paint", "gold-paint", "alum-bronze", "specular-orange-phenolic")


def mlp_reference(path, member, x):
    """The network evaluated straight from the h5 datasets, float64, no code shared with core."""
    with zipfile.ZipFile(path) as z, h5py.File(io.BytesIO(z.read(member)), "r") as f:
        w = {k: np.array(f[f"{k.split('/')[0]}/{k}"], dtype=np.float64) for k in _KEYS}
    h = np.maximum(x @ w["dense_1/kernel:0"] + w["dense_1/bias:0"], 0.0)
    h = np.maximum(h @ w["dense_2/kernel:0"] + w["dense_2/bias:0"], 0.0)
    return np.maximum(np.exp(h @ w["dense_3/kernel:0"] + w["dense_3/bias:0"]) - 1.0, 0.0)


_KEYS = [f"dense_{i}/{p}:0" for i in (1, 2, 3) for p in ("kernel", "bias")]


@pytest.fixture(scope="module")
def gold(nbrdf_zip):
    return nbrdf.load_network(nbrdf_zip, "gold-paint")


def write_h5(path, shapes=None, drop=None):
    shapes = shapes or {"dense_1": (6, 21), "dense_2": (21, 21), "dense_3": (21, 3)}
    rng = np.random.default_rng(1)
    with h5py.File(path, "w") as f:
        for layer, shape in shapes.items():
            for part, shp in (("kernel", shape), ("bias", shape[1:])):
                key = f"{layer}/{layer}/{part}:0"
                if key != drop:
                    f[key] = rng.normal(0, 0.1, shp).astype(np.float32)
    return path


# -- reading ---------------------------------------------------------------------------------------


def test_zip_lists_the_hundred_merl_materials(nbrdf_zip):
    names = nbrdf.list_materials(nbrdf_zip)
    assert len(names) == 100 and names == sorted(names)
    assert set(PAPER) <= set(names) and "white-diffuse-bball" in names


def test_load_network_has_keras_layout(gold, nbrdf_zip):
    assert gold.name == "gold-paint"
    assert [k.shape for k in gold.kernels] == [(6, 21), (21, 21), (21, 3)]
    assert [b.shape for b in gold.biases] == [(21,), (21,), (3,)]
    assert all(a.dtype == np.float32 for a in (*gold.kernels, *gold.biases))
    assert gold.source.endswith("merl_nbrdf/gold-paint.h5") and str(nbrdf_zip) in gold.source


def test_single_h5_reads_like_the_zip_member(nbrdf_zip, tmp_path, gold):
    with zipfile.ZipFile(nbrdf_zip) as z:
        (tmp_path / "gold-paint.h5").write_bytes(z.read("merl_nbrdf/gold-paint.h5"))
    net = nbrdf.load_network(tmp_path / "gold-paint.h5")
    assert net.name == "gold-paint"
    assert nbrdf.list_materials(tmp_path / "gold-paint.h5") == ["gold-paint"]
    for a, b in zip((*net.kernels, *net.biases), (*gold.kernels, *gold.biases), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ConfigError, match="not 'chrome'"):
        nbrdf.load_network(tmp_path / "gold-paint.h5", "chrome")


def test_iter_networks_keeps_the_order_asked(nbrdf_zip):
    got = [n.name for n in nbrdf.iter_networks(nbrdf_zip, ["pvc", "chrome", "gold-paint"])]
    assert got == ["pvc", "chrome", "gold-paint"]


def test_unknown_material_is_a_config_error_with_a_hint(nbrdf_zip):
    with pytest.raises(ConfigError, match=r"no material 'gold-pant'.*gold-paint"):
        nbrdf.load_network(nbrdf_zip, "gold-pant")
    with pytest.raises(ConfigError, match="holds 100 materials"):
        nbrdf.load_network(nbrdf_zip)


def test_not_a_zip_nor_h5(tmp_path):
    p = tmp_path / "notes.zip"
    p.write_text("hello")
    with pytest.raises(FormatError, match=r"notes\.zip: neither a zip"):
        nbrdf.list_materials(p)
    with pytest.raises(FormatError, match="no such file"):
        nbrdf.load_network(tmp_path / "missing.zip")
    with pytest.raises(FormatError, match="is a folder"):
        nbrdf.load_network(tmp_path)


def test_zip_without_networks(tmp_path):
    p = tmp_path / "empty.zip"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("merl_nbrdf/readme.txt", "nothing")
    with pytest.raises(FormatError, match=r"empty\.zip: no Neural-BRDF \.h5"):
        nbrdf.list_materials(p)


def test_missing_dataset_and_wrong_shape(tmp_path):
    p = write_h5(tmp_path / "a.h5", drop="dense_2/dense_2/bias:0")
    with pytest.raises(FormatError, match=r"a\.h5: missing dataset dense_2/dense_2/bias:0"):
        nbrdf.load_network(p)
    bad = {"dense_1": (6, 21), "dense_2": (21, 20), "dense_3": (21, 3)}
    p = write_h5(tmp_path / "b.h5", shapes=bad)
    with pytest.raises(FormatError, match=r"b\.h5: dense_2/dense_2/kernel:0 has shape \(21, 20\)"):
        nbrdf.load_network(p)


def test_bad_member_inside_a_zip_names_zip_and_member(tmp_path):
    p = tmp_path / "nets.zip"
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        f["dense_1/dense_1/kernel:0"] = np.zeros((6, 21), np.float32)
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("merl_nbrdf/broken.h5", buf.getvalue())
        z.writestr("merl_nbrdf/garbage.h5", b"not hdf5 at all")
    with pytest.raises(FormatError, match=r"nets\.zip:merl_nbrdf/broken\.h5: missing dataset"):
        nbrdf.load_network(p, "broken")
    with pytest.raises(FormatError, match=r"nets\.zip:merl_nbrdf/garbage\.h5: not a readable HDF5"):
        nbrdf.load_network(p, "garbage")


def test_non_finite_weights_are_refused(tmp_path):
    p = write_h5(tmp_path / "nan.h5")
    with h5py.File(p, "r+") as f:
        f["dense_3/dense_3/bias:0"][0] = np.nan
    with pytest.raises(FormatError, match="NaN or infinite weights"):
        nbrdf.load_network(p)


# -- decoding --------------------------------------------------------------------------------------


def test_encoding_is_the_half_and_difference_vector():
    th = np.array([0.0, 0.3, 1.0, 1.4])
    td = np.array([0.2, 0.0, 0.7, 1.2])
    pd = np.array([0.5, 1.0, 2.5, 3.0])
    x = nbrdf.encode(th, td, pd)
    assert x.shape == (4, 6)
    wi, wo = from_half_diff(th, td, pd)
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=1, keepdims=True)
    np.testing.assert_allclose(x[:, :3], h, atol=1e-12)  # φh = 0: half vector in the xz plane
    _, _, td2, pd2 = half_diff(wi, wo)
    d = np.stack([np.sin(td2) * np.cos(pd2), np.sin(td2) * np.sin(pd2), np.cos(td2)], axis=1)
    np.testing.assert_allclose(x[:, 3:], d, atol=1e-12)


def test_decode_matches_an_independent_evaluation(nbrdf_zip, gold, small_grid):
    b = nbrdf.decode(gold, small_grid)
    assert b.values.dtype == np.float64 and b.values.shape == (3, *small_grid.shape)
    assert b.name == "gold-paint" and b.meta["tabulation"] == "lower-edge"
    th, td, pd = small_grid.positions()
    bins = [(0, 0, 0), (0, 3, 7), (2, 5, 16), (7, 9, 31), (12, 2, 4), (15, 0, 0)]
    i, j, k = (np.array(a) for a in zip(*bins, strict=True))
    assert small_grid.valid[i, j, k].all()
    x = nbrdf.encode(th[i], td[j], pd[k])
    want = mlp_reference(nbrdf_zip, "merl_nbrdf/gold-paint.h5", x)
    np.testing.assert_allclose(b.values[:, i, j, k].T, want, rtol=2e-5)
    np.testing.assert_allclose(nbrdf.evaluate(gold, th[i], td[j], pd[k]), want, rtol=2e-5)
    np.testing.assert_allclose(gold(x, dtype=np.float64), want, rtol=1e-12)


def test_small_grid_equals_full_grid_where_positions_coincide(gold):
    full = nbrdf.decode(gold, MERL_GRID).values
    coarse_grid = Grid(9, 9, 18)  # positions are every 10th of MERL's
    coarse = nbrdf.decode(gold, coarse_grid).values
    sub = full[:, ::10, ::10, ::10]
    # Bins whose lower edge is below the horizon take their value elsewhere in the bin, which
    # differs between the grids.
    th, td, pd = coarse_grid.tabulation_points()
    lo = coarse_grid.mesh()
    at_edge = (th == lo[0]) & (td == lo[1]) & (pd == lo[2])
    both = np.isfinite(coarse) & np.isfinite(sub) & at_edge
    assert both[0].sum() > 0.6 * coarse_grid.size
    np.testing.assert_allclose(coarse[both], sub[both], rtol=1e-5)


def test_valid_bins_finite_non_negative_and_invalid_nan(nbrdf_zip, small_grid):
    for net in nbrdf.iter_networks(nbrdf_zip, ["chrome", "white-diffuse-bball", "black-fabric"]):
        v = nbrdf.decode(net, small_grid).values
        valid = small_grid.reachable
        assert np.isfinite(v[:, valid]).all()
        assert (v[:, valid] >= 0).all()
        assert np.isnan(v[:, ~valid]).all()


def test_float64_arithmetic_agrees_with_float32(gold, small_grid):
    a = nbrdf.decode(gold, small_grid).values
    b = nbrdf.decode(gold, small_grid, dtype=np.float64).values
    np.testing.assert_allclose(a, b, rtol=2e-5, equal_nan=True)


def test_decode_values_writes_into_a_given_array_with_zero_invalid(gold, small_grid):
    out = np.full((3, *small_grid.shape), -7.0, dtype=np.float32)
    got = nbrdf.decode_values(gold, small_grid, out=out, invalid=0.0)
    assert got is out and (out[:, ~small_grid.reachable] == 0).all() and (out >= 0).all()
    with pytest.raises(ValueError, match="C-contiguous"):
        nbrdf.decode_values(gold, small_grid, out=np.empty((3, 4, 4, 4)))


def test_physically_sensible_materials(nbrdf_zip, small_grid):
    nets = {
        n.name: n for n in nbrdf.iter_networks(nbrdf_zip, [*PAPER, "chrome", "white-diffuse-bball"])
    }
    v = {name: nbrdf.decode(net, small_grid).values for name, net in nets.items()}
    # gold paint is gold at its specular peak (θh = θd = 0): red above green above blue
    r, g, b = v["gold-paint"][:, 0, 0, 0]
    assert r > g > b > 0 and r > 2 * b
    # a dielectric's highlight is white, its body colour is not: orange phenolic
    peak = v["specular-orange-phenolic"][:, 0, 0, 0]
    body = v["specular-orange-phenolic"][:, 8, 2, 0]  # θh ≈ 22°, away from the highlight
    assert peak.max() / peak.min() < 1.3 and body[0] > 10 * body[2]
    # chrome: a mirror-like spike; the diffuse basketball: no spike, nearly flat and grey
    assert v["chrome"][:, 0, 0, 0].min() > 1e4 * v["chrome"][:, 8, 2, 0].max()
    ball = v["white-diffuse-bball"]
    assert ball[:, 0, 0, 0].max() / ball[:, 8, 2, 0].min() < 3
    th, td, _ = small_grid.positions()
    near = (th < np.radians(45))[:, None] & (td < np.radians(45))[None, :]
    flat = ball[1][near]  # green over a wide cone around the normal
    assert flat.max() / flat.min() < 3 and 0.05 < flat.mean() < 0.3
    # dark red paint: diffuse and red
    red = v["dark-red-paint"][:, near]
    assert red[0].max() / red[0].min() < 1.5 and (red[0] > 3 * red[2]).all()


@pytest.mark.slow
def test_full_resolution_matches_independent_evaluation(nbrdf_zip, gold):
    b = nbrdf.decode(gold)
    th, td, pd = MERL_GRID.tabulation_points()
    m = MERL_GRID.reachable
    want = mlp_reference(nbrdf_zip, "merl_nbrdf/gold-paint.h5", nbrdf.encode(th[m], td[m], pd[m]))
    np.testing.assert_allclose(b.values[:, m].T, want, rtol=5e-5, atol=1e-7)
    assert np.isnan(b.values[:, ~m]).all() and m.sum() > 1_000_000


@pytest.fixture(scope="module")
def gold_table(gold):
    return nbrdf.decode(gold)


@pytest.mark.shared_data
def test_decoded_material_reads_the_reference_readers_bin_on_structured_sets(gold_table):
    """gold-paint decoded at full resolution: eval reads BRDFRead.cpp's bin on random pairs,
    in-plane pairs, mirror pairs and whole-degree angles (its peak makes neighbours differ)."""
    assert_reads_the_readers_bins(gold_table, seed=9)


@pytest.mark.shared_data
def test_every_bin_a_valid_pair_reaches_holds_a_value(gold, gold_table):
    assert np.array_equal(gold_table.measured(), MERL_GRID.reachable)
    # Lower edges where valid; the others at a valid point inside the bin.
    points, lower = MERL_GRID.tabulation_points(), MERL_GRID.mesh()
    moved = np.any([a != b for a, b in zip(points, lower, strict=True)], axis=0)
    assert moved.sum() == 2612 and not (moved & ~MERL_GRID.reachable).any()
    th, td, pd = (a[moved] for a in points)
    np.testing.assert_allclose(gold_table.values[:, moved].T, nbrdf.evaluate(gold, th, td, pd))
