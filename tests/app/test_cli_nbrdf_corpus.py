"""``brdflab import-nbrdf`` and ``brdflab corpus build|info`` end to end."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from app.cli.main import main
from core import merl
from core.brdf import TabulatedBrdf
from core.grid import Grid
from core.materials import corpus, nbrdf


def run_json(capsys, *argv):
    status = main([*argv, "--json"])
    captured = capsys.readouterr()
    return status, (json.loads(captured.out) if captured.out.strip() else None), captured.err


def test_import_one_material_round_trips_through_merl(capsys, nbrdf_zip, tmp_path):
    status, out, _ = run_json(
        capsys,
        "import-nbrdf",
        str(nbrdf_zip),
        "--name",
        "gold-paint",
        "--grid",
        "16x16x32",
        "--out",
        str(tmp_path / "nb"),
    )
    assert status == 0 and out["count"] == 1 and out["tabulation"] == "lower-edge"
    path = tmp_path / "nb" / "gold-paint.binary"
    assert out["files"] == [{"name": "gold-paint", "file": str(path)}]
    back = merl.load(path)
    want = nbrdf.decode(nbrdf.load_network(nbrdf_zip, "gold-paint"), Grid(16, 16, 32)).values
    assert back.grid == Grid(16, 16, 32)
    np.testing.assert_array_equal(np.isnan(back.values), np.isnan(want))
    np.testing.assert_allclose(back.values, want, rtol=1e-15, equal_nan=True)


def test_import_several_names_and_to_a_file(capsys, nbrdf_zip, tmp_path):
    status, out, _ = run_json(
        capsys,
        "import-nbrdf",
        str(nbrdf_zip),
        "--name",
        "chrome,pvc",
        "--name",
        "teflon",
        "--grid",
        "8x8x16",
        "--out",
        str(tmp_path / "d"),
    )
    assert status == 0 and [f["name"] for f in out["files"]] == ["chrome", "pvc", "teflon"]
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == [
        "chrome.binary",
        "pvc.binary",
        "teflon.binary",
    ]
    status, _, _ = run_json(
        capsys,
        "import-nbrdf",
        str(nbrdf_zip),
        "--name",
        "pvc",
        "--grid",
        "8x8x16",
        "--out",
        str(tmp_path / "one.binary"),
    )
    assert status == 0 and merl.load(tmp_path / "one.binary").grid == Grid(8, 8, 16)


def test_import_a_single_h5(capsys, nbrdf_zip, tmp_path):
    with zipfile.ZipFile(nbrdf_zip) as z:
        (tmp_path / "chrome.h5").write_bytes(z.read("merl_nbrdf/chrome.h5"))
    status, out, _ = run_json(
        capsys,
        "import-nbrdf",
        str(tmp_path / "chrome.h5"),
        "--grid",
        "8x8x16",
        "--out",
        str(tmp_path / "c.binary"),
    )
    assert status == 0 and out["count"] == 1
    want = nbrdf.decode(nbrdf.load_network(tmp_path / "chrome.h5"), Grid(8, 8, 16)).values
    np.testing.assert_allclose(merl.load(tmp_path / "c.binary").values, want, equal_nan=True)
    (tmp_path / "d").mkdir()
    assert (
        main(
            [
                "import-nbrdf",
                str(tmp_path / "chrome.h5"),
                "--grid",
                "8x8x16",
                "--out",
                str(tmp_path / "d"),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "import-nbrdf",
                str(tmp_path / "chrome.h5"),
                "--grid",
                "8x8x16",
                "--out",
                str(tmp_path / "plain"),
            ]
        )
        == 0
    )
    assert (tmp_path / "d" / "chrome.binary").is_file() and (tmp_path / "plain").is_file()


def test_import_list(capsys, nbrdf_zip):
    status, out, _ = run_json(capsys, "import-nbrdf", str(nbrdf_zip), "--list")
    assert status == 0 and out["count"] == 100 and "gold-paint" in out["names"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--name", "gold-pant", "--out", "{tmp}/x"], "no material 'gold-pant' (did you mean"),
        (["--out", "{tmp}/all.binary"], "a file name, but"),
        ([], "--out DIR|F is required"),
        (["--grid", "9x9", "--out", "{tmp}/x"], "grid must look like 90x90x180, got '9x9'"),
    ],
)
def test_import_errors_are_one_line(capsys, nbrdf_zip, tmp_path, args, message):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    status = main(["import-nbrdf", str(nbrdf_zip), *args])
    err = capsys.readouterr().err
    assert status == 2 and message in err and err.count("\n") == 1
    assert err.startswith("brdflab: error: ")


def test_import_of_a_non_network_file(capsys, tmp_path):
    (tmp_path / "x.zip").write_bytes(b"PK nonsense")
    status = main(["import-nbrdf", str(tmp_path / "x.zip"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and "x.zip: neither a zip" in err


def test_corpus_build_and_info_from_nbrdf(capsys, nbrdf_zip, tmp_path):
    status, out, _ = run_json(
        capsys,
        "corpus",
        "build",
        "--source",
        f"nbrdf:{nbrdf_zip}",
        "--exclude",
        "gold-paint,chrome",
        "--paper-holdout",
        "--grid",
        "8x8x16",
        "--out",
        str(tmp_path / "c"),
    )
    assert status == 0 and out["materials"] == 95 and out["grid"] == [8, 8, 16]
    assert out["excluded"] == [
        "gold-paint",
        "chrome",
        *corpus.PAPER_TEST_MATERIALS[:1],
        *corpus.PAPER_TEST_MATERIALS[2:],
    ]
    c = corpus.load(tmp_path / "c")
    assert len(c) == 95 and isinstance(c.values, np.memmap)
    status, info, _ = run_json(capsys, "corpus", "info", str(tmp_path / "c"))
    assert status == 0 and info["sha256"] == c.identity and info["names"] == list(c.names)
    assert main(["corpus", "info", str(tmp_path / "c"), "--names"]) == 0
    text = capsys.readouterr().out
    assert "corpus of 95 materials" in text and "pvc" in text


def test_corpus_build_from_merl_folder(capsys, tmp_path, rng):
    grid = Grid(8, 8, 16)
    (tmp_path / "m").mkdir()
    for i in range(3):
        values = rng.uniform(0.0, 1.0, (3, *grid.shape))
        merl.save(TabulatedBrdf(values, name=f"b{i}"), tmp_path / "m" / f"b{i}.binary")
    status, out, _ = run_json(
        capsys,
        "corpus",
        "build",
        "--source",
        f"merl:{tmp_path / 'm'}",
        "--grid",
        "8x8x16",
        "--exclude",
        "b1",
        "--out",
        str(tmp_path / "c"),
    )
    assert status == 0 and out["names"] == ["b0", "b2"]


def test_corpus_build_synthetic_and_default_json_placement(capsys, tmp_path):
    status = main(
        [
            "corpus",
            "--json",
            "build",
            "--source",
            "synthetic:3",
            "--grid",
            "4x4x8",
            "--out",
            str(tmp_path / "s"),
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert status == 0 and out["materials"] == 3 and out["source"] == "synthetic:3"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["corpus", "info", "{tmp}"], "not a corpus (no corpus.json"),
        (
            [
                "corpus",
                "build",
                "--source",
                "synthetic:2",
                "--grid",
                "4x4x8",
                "--exclude",
                "nope",
                "--out",
                "{tmp}/c",
            ],
            "cannot leave out 'nope'",
        ),
        (["corpus", "build", "--source", "bogus", "--out", "{tmp}/c"], "source 'bogus'"),
    ],
)
def test_corpus_errors_are_one_line(capsys, tmp_path, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    status, out, err = run_json(capsys, *argv)
    assert status == 2 and message in err and err.count("\n") == 1
    assert message in out["error"]


def test_corpus_needs_a_subcommand(capsys):
    assert main(["corpus"]) == 2
    assert "SUBCOMMAND" in capsys.readouterr().err
