"""Corpus folders: building from Neural-BRDF, MERL files and synthetic materials; loading them."""

from __future__ import annotations

import hashlib
import json
import os
import sys
import types

import numpy as np
import pytest

from core import merl
from core.brdf import TabulatedBrdf
from core.errors import ConfigError, FormatError
from core.grid import Grid, parse_grid
from core.materials import corpus, nbrdf
from core.materials.models.base import Material

TINY = Grid(8, 8, 16)


@pytest.fixture(scope="module")
def nbrdf_corpus(nbrdf_zip, tmp_path_factory):
    """All the Neural-BRDF materials but two, on a 16x16x32 grid, built once."""
    out = tmp_path_factory.mktemp("corpus") / "nb"
    calls = []
    c = corpus.build(
        f"nbrdf:{nbrdf_zip}",
        out,
        exclude="gold-paint, alum-bronze",
        grid=Grid(16, 16, 32),
        progress=lambda *a: calls.append(a),
    )
    return c, calls


class StandIn(Material):
    """A Lambertian stand-in for the synthetic library's materials."""

    model = "stand-in"

    def __init__(self, name: str, albedo) -> None:
        super().__init__(name)
        self.albedo = np.asarray(albedo, dtype=np.float64)

    def _eval(self, wi, wo):
        return np.tile(self.albedo / np.pi, (wi.shape[0], 1))

    def params(self) -> dict:
        return {"albedo": self.albedo.tolist()}


@pytest.fixture
def fake_library(monkeypatch):
    """Replace core.materials.models.library with a module whose synthetic_materials records its
    calls."""
    calls = []

    def synthetic_materials(n, seed=0):
        calls.append((n, seed))
        rng = np.random.default_rng(seed)
        return [StandIn(f"standin-{i:03d}", rng.uniform(0.05, 0.95, 3)) for i in range(n)]

    module = types.ModuleType("core.materials.models.library")
    module.synthetic_materials = synthetic_materials
    monkeypatch.setitem(sys.modules, "core.materials.models.library", module)
    return calls


# -- building from Neural-BRDF ---------------------------------------------------------------------


def test_nbrdf_corpus_layout_and_metadata(nbrdf_corpus, nbrdf_zip):
    c, calls = nbrdf_corpus
    names = [n for n in nbrdf.list_materials(nbrdf_zip) if n not in ("gold-paint", "alum-bronze")]
    assert list(c.names) == names and len(c) == 98
    assert isinstance(c.values, np.memmap) and c.values.mode == "r"
    assert c.values.dtype == np.float32 and c.values.shape == (98, 3, 16, 16, 32)
    assert c.excluded == ("gold-paint", "alum-bronze")
    meta = json.loads((c.path / "corpus.json").read_text())
    assert meta["schema"] == corpus.SCHEMA and meta["format"] == "brdflab-corpus"
    assert meta["grid"] == [16, 16, 32] and meta["dtype"] == "float32"
    assert meta["tabulation"] == "lower-edge" and meta["source"] == f"nbrdf:{nbrdf_zip}"
    data = (c.path / "values.f32").read_bytes()
    assert len(data) == 98 * 3 * 16 * 16 * 32 * 4
    assert c.identity == hashlib.sha256(data).hexdigest()
    assert sorted(os.listdir(c.path)) == ["corpus.json", "values.f32"]
    assert calls[0] == (1, 98, names[0]) and calls[-1] == (98, 98, names[-1]) and len(calls) == 98


def test_nbrdf_corpus_values_equal_decode(nbrdf_corpus, nbrdf_zip):
    c, _ = nbrdf_corpus
    grid = c.grid
    for name in ("dark-red-paint", "chrome", "specular-orange-phenolic"):
        want = nbrdf.decode(nbrdf.load_network(nbrdf_zip, name), grid).values
        row = np.asarray(c.values[c.index(name)])
        np.testing.assert_array_equal(row[:, grid.valid], want[:, grid.valid].astype(np.float32))
        assert (row[:, ~grid.valid] == 0).all()
        b = c.brdf(name)
        assert b.values.dtype == np.float64 and b.name == name
        # float32 arithmetic, exactly the same; a corpus keeps the bins valid at their centres
        # (the decode also fills the few others a valid direction pair reaches).
        np.testing.assert_array_equal(b.values, np.where(grid.valid, want, np.nan))
        assert b.meta["tabulation"] == "lower-edge"


def test_memmap_is_read_only(nbrdf_corpus):
    c, _ = nbrdf_corpus
    with pytest.raises(ValueError, match="read-only"):
        c.values[0, 0, 0, 0, 0] = 1.0


def test_matrix_rows_are_materials_and_columns_valid_bins(nbrdf_corpus):
    c, _ = nbrdf_corpus
    valid = np.flatnonzero(c.grid.valid)
    m = c.matrix(1, materials=["chrome", 0])
    assert m.shape == (2, valid.size) and m.dtype == np.float32
    np.testing.assert_array_equal(m[0], np.asarray(c.values[c.index("chrome"), 1]).ravel()[valid])
    np.testing.assert_array_equal(m[1], np.asarray(c.values[0, 1]).ravel()[valid])
    full = c.matrix()
    assert full.shape == (98, 3, valid.size) and (full >= 0).all()


def test_index_errors(nbrdf_corpus):
    c, _ = nbrdf_corpus
    assert c.index(-1) == 97 and "chrome" in c and "gold-paint" not in c
    with pytest.raises(ConfigError, match=r"no material 'gold-paint' in the corpus"):
        c.brdf("gold-paint")
    with pytest.raises(ConfigError, match="no material #98"):
        c.index(98)


def test_summary_is_json_able(nbrdf_corpus):
    c, _ = nbrdf_corpus
    s = json.loads(json.dumps(c.summary()))
    assert s["materials"] == 98 and s["grid"] == [16, 16, 32] and s["sha256"] == c.identity


# -- exclusion, sources, grids ---------------------------------------------------------------------


def test_exclude_unknown_name_is_an_error_naming_it(nbrdf_zip, tmp_path):
    with pytest.raises(ConfigError, match=r"cannot leave out 'gold-pant'.*did you mean gold-paint"):
        corpus.build(
            f"nbrdf:{nbrdf_zip}", tmp_path / "c", exclude=["chrome", "gold-pant"], grid=TINY
        )
    assert not (tmp_path / "c").exists()


def test_excluding_everything_is_an_error(tmp_path, fake_library):
    with pytest.raises(ConfigError, match="every material is excluded"):
        corpus.build("synthetic:2", tmp_path / "c", exclude="standin-000,standin-001", grid=TINY)


def test_paper_holdout_leaves_96(nbrdf_zip, tmp_path):
    c = corpus.build(
        f"nbrdf:{nbrdf_zip}", tmp_path / "c", exclude=corpus.PAPER_TEST_MATERIALS, grid=TINY
    )
    assert len(c) == 96 and not set(corpus.PAPER_TEST_MATERIALS) & set(c.names)


def test_parse_source_and_grid():
    assert corpus.parse_source("synthetic") == corpus.Source("synthetic")
    assert corpus.parse_source("synthetic:7").count == 7
    s = corpus.parse_source("merl:/data/brdfs")
    assert s.kind == "merl" and str(s.path) == "/data/brdfs" and str(s) == "merl:/data/brdfs"
    for bad in ("synthetic:0", "synthetic:x", "merl:", "nbrdf", "binary:x"):
        with pytest.raises(ConfigError, match="source"):
            corpus.parse_source(bad)
    assert parse_grid("90x90x180") == Grid(90, 90, 180)
    for bad in ("90x90", "0x4x4", "axbxc", ""):
        with pytest.raises(ConfigError, match="grid"):
            parse_grid(bad)


def test_default_source_is_the_shared_zip(nbrdf_zip):
    kind, _, path = corpus.default_source().partition(":")
    assert kind == "nbrdf" and os.path.samefile(path, nbrdf_zip)


def test_synthetic_source_calls_the_library(tmp_path, fake_library):
    c = corpus.build("synthetic:5", tmp_path / "s", grid=TINY)
    assert fake_library == [(5, 0)]
    assert c.names == tuple(f"standin-{i:03d}" for i in range(5)) and c.source == "synthetic:5"
    rng = np.random.default_rng(0)
    for i in range(5):
        albedo = rng.uniform(0.05, 0.95, 3)
        row = np.asarray(c.values[i])
        want = np.broadcast_to((albedo / np.pi)[:, None], (3, int(TINY.valid.sum())))
        np.testing.assert_allclose(row[:, TINY.valid], want, rtol=1e-6)
        assert (row[:, ~TINY.valid] == 0).all()
    corpus.build("synthetic", tmp_path / "d", grid=TINY)
    assert fake_library[-1] == (corpus.N_SYNTHETIC, 0) and corpus.N_SYNTHETIC >= 100


def test_synthetic_default_uses_the_real_library(tmp_path):
    c = corpus.build("synthetic", tmp_path / "s", grid=Grid(6, 6, 12))
    assert len(c) >= 100 and len(set(c.names)) == len(c)
    m = c.matrix().reshape(len(c), -1).astype(np.float64)
    assert np.isfinite(m).all() and (m >= 0).all()
    # varied: no two materials alike, and many independent directions
    assert np.unique(m, axis=0).shape[0] == len(c)
    assert np.linalg.matrix_rank(m, tol=1e-6 * np.linalg.norm(m, 2)) >= 20


def write_merl_folder(folder, grid, rng, n=3):
    folder.mkdir()
    tables = {}
    for i in range(n):
        values = rng.uniform(0.01, 2.0, (3, *grid.shape))
        values[:, ~grid.valid] = np.nan
        if i == 1:
            values[:, 3, 2, 1] = np.nan  # an unmeasured but valid bin
        b = TabulatedBrdf(values, name=f"m{i}")
        merl.save(b, folder / f"m{i}.binary")
        tables[f"m{i}"] = merl.load(folder / f"m{i}.binary").values
    (folder / "notes.txt").write_text("not a BRDF")
    return tables


def test_merl_folder_source(tmp_path, small_grid, rng):
    tables = write_merl_folder(tmp_path / "merl", small_grid, rng)
    assert small_grid.valid[3, 2, 1]
    c = corpus.build(f"merl:{tmp_path / 'merl'}", tmp_path / "c", grid=small_grid)
    assert c.names == ("m0", "m1", "m2")
    for i, (name, values) in enumerate(tables.items()):
        row = np.asarray(c.values[i])
        want = np.nan_to_num(values, nan=0.0).astype(np.float32)
        np.testing.assert_array_equal(row, want)
        got = c.brdf(name).values
        np.testing.assert_allclose(
            got[:, small_grid.valid], np.nan_to_num(values)[:, small_grid.valid], rtol=1e-7
        )
    assert c.meta["zero_filled"] == {"m1": 1}
    assert c.meta["origins"] == ["m0.binary", "m1.binary", "m2.binary"]


def test_merl_folder_resampled_to_a_coarser_grid(tmp_path, small_grid, rng):
    tables = write_merl_folder(tmp_path / "merl", small_grid, rng)
    c = corpus.build(f"merl:{tmp_path / 'merl'}", tmp_path / "c", exclude="m1", grid=TINY)
    assert c.names == ("m0", "m2")
    # TINY's positions are every second position of the 16x16x32 grid
    for i, name in enumerate(c.names):
        want = tables[name][:, ::2, ::2, ::2]
        ok = TINY.valid & np.isfinite(want).all(axis=0)
        np.testing.assert_allclose(np.asarray(c.values[i])[:, ok], want[:, ok], rtol=1e-5)


def test_merl_source_errors(tmp_path):
    with pytest.raises(ConfigError, match="is not a folder"):
        corpus.build(f"merl:{tmp_path / 'none'}", tmp_path / "c")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match=r"no \.binary files"):
        corpus.build(f"merl:{tmp_path / 'empty'}", tmp_path / "c")
    (tmp_path / "empty" / "bad.binary").write_bytes(b"\x01\x02")
    with pytest.raises(FormatError, match=r"bad\.binary: truncated header"):
        corpus.build(f"merl:{tmp_path / 'empty'}", tmp_path / "c")
    assert not (tmp_path / "c" / "corpus.json").exists()


# -- crash safety ----------------------------------------------------------------------------------


def test_failure_midway_leaves_no_corpus_and_no_temporaries(nbrdf_zip, tmp_path, monkeypatch):
    real = nbrdf.decode_values
    count = {"n": 0}

    def flaky(*args, **kwargs):
        count["n"] += 1
        if count["n"] % 3 == 0:
            raise RuntimeError("power cut")
        return real(*args, **kwargs)

    monkeypatch.setattr(nbrdf, "decode_values", flaky)
    out = tmp_path / "c"
    with pytest.raises(RuntimeError, match="power cut"):
        corpus.build(f"nbrdf:{nbrdf_zip}", out, grid=TINY)
    assert not out.exists()  # the build made the folder, and takes it away again
    out.mkdir()  # a folder that was there stays, empty
    with pytest.raises(RuntimeError, match="power cut"):
        corpus.build(f"nbrdf:{nbrdf_zip}", out, grid=TINY)
    assert out.is_dir() and os.listdir(out) == []
    with pytest.raises(FormatError, match="not a corpus"):
        corpus.load(out)


def test_failed_rebuild_keeps_the_old_corpus(tmp_path, fake_library, monkeypatch):
    old = corpus.build("synthetic:3", tmp_path / "c", grid=TINY)
    ident = old.identity

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(corpus, "tabulate", boom)
    with pytest.raises(KeyboardInterrupt):
        corpus.build("synthetic:4", tmp_path / "c", grid=TINY)
    again = corpus.load(tmp_path / "c")
    assert len(again) == 3 and again.identity == ident
    assert sorted(os.listdir(tmp_path / "c")) == ["corpus.json", "values.f32"]


def test_rebuild_replaces_and_stale_temporaries_are_removed(tmp_path, fake_library):
    out = tmp_path / "c"
    corpus.build("synthetic:3", out, grid=TINY)
    stale = out / ".values.f32.tmp-999999999-dead"  # no such process
    stale.write_bytes(b"x" * 10)
    c = corpus.build("synthetic:2", out, grid=Grid(4, 4, 8))
    assert len(c) == 2 and c.grid == Grid(4, 4, 8) and not stale.exists()


# -- loading errors --------------------------------------------------------------------------------


@pytest.fixture
def tiny_corpus(tmp_path, fake_library):
    return corpus.build("synthetic:3", tmp_path / "c", grid=TINY)


def test_truncated_values_is_a_clear_error(tiny_corpus):
    path = tiny_corpus.path / "values.f32"
    size = path.stat().st_size
    del tiny_corpus
    with open(path, "r+b") as f:
        f.truncate(size - 4)
    with pytest.raises(
        FormatError, match=r"values\.f32: .* bytes, but 3 materials .* \(truncated\)"
    ):
        corpus.load(path.parent)


def test_missing_values_file(tiny_corpus):
    (tiny_corpus.path / "values.f32").unlink()
    with pytest.raises(FormatError, match=r"corpus values missing \(values\.f32 not found\)"):
        corpus.load(tiny_corpus.path)


def test_wrong_schema_and_bad_json(tiny_corpus):
    jpath = tiny_corpus.path / "corpus.json"
    meta = json.loads(jpath.read_text())
    jpath.write_text(json.dumps({**meta, "schema": 99}))
    with pytest.raises(FormatError, match="schema version 99, this brdflab reads version 1"):
        corpus.load(tiny_corpus.path)
    jpath.write_text(json.dumps({**meta, "grid": [8, 8]}))
    with pytest.raises(FormatError, match="'grid' must be three positive integers"):
        corpus.load(tiny_corpus.path)
    jpath.write_text(json.dumps({**meta, "names": ["a", "a", "b"]}))
    with pytest.raises(FormatError, match="unique names"):
        corpus.load(tiny_corpus.path)
    jpath.write_text(json.dumps({**meta, "values_file": "../elsewhere.f32"}))
    with pytest.raises(FormatError, match="inside the corpus folder"):
        corpus.load(tiny_corpus.path)
    jpath.write_text("{not json")
    with pytest.raises(FormatError, match=r"corpus\.json: not valid JSON"):
        corpus.load(tiny_corpus.path)
    jpath.write_text(json.dumps({"hello": 1}))
    with pytest.raises(FormatError, match="not a brdflab corpus"):
        corpus.load(tiny_corpus.path)


def test_missing_folder(tmp_path):
    with pytest.raises(FormatError, match="no such folder"):
        corpus.load(tmp_path / "nope")
    (tmp_path / "f").write_text("x")
    with pytest.raises(FormatError, match="not a folder"):
        corpus.load(tmp_path / "f")
    with pytest.raises(ConfigError, match="not a folder"):
        corpus.build("synthetic:1", tmp_path / "f", grid=TINY)
