"""``brdflab export``: from a MERL file or a session folder, and its one-line errors."""

from __future__ import annotations

import os

import numpy as np
import pytest

from app.cli.main import main
from core import merl
from core.acquisition.hdr import read_exr
from core.acquisition.session import measured_table

from ..core.test_export import filled_session, random_table
from .cli_run import run_json


@pytest.fixture
def truth(small_grid, rng):
    return random_table(small_grid, rng, holes=0.0, name="gold")


@pytest.fixture
def session(tmp_path, truth, rng):
    return filled_session(tmp_path / "session", truth, rng)


def test_export_of_a_file_writes_every_output(truth, tmp_path, capsys):
    src = tmp_path / "gold.binary"
    merl.save(truth, src)
    code, res, err = run_json(
        capsys,
        [
            "export",
            str(src),
            "--out",
            str(tmp_path / "out"),
            "--phi-d",
            "0,90",
            "--reference",
            str(src),
        ],
    )
    assert code == 0, err
    names = [os.path.basename(f) for f in res["files"]]
    assert names == [
        "gold.binary",
        "gold-phid000.exr",
        "gold-phid090.exr",
        "gold-table.exr",
        "gold-sphere.png",
        "gold-slice.png",
        "gold-polar.png",
        "gold-report.html",
    ]
    assert res["table"] == "file" and res["grid"] == list(truth.grid.shape)
    out = tmp_path / "out"
    assert (out / "gold.binary").read_bytes() == src.read_bytes()
    _, meta = read_exr(out / "gold-phid090.exr")
    assert meta["phi_d_deg"] == 90.0 and meta["provenance"]["source"] == str(src)
    assert "0.00 %" in (out / "gold-report.html").read_text()  # against itself
    # Human mode lists the files.
    assert main(["export", str(src), "--out", str(out), "--name", "again"]) == 0
    assert str(out / "again-report.html") in capsys.readouterr().out


def test_session_without_reconstruction_exports_the_measured_bins(session, tmp_path, capsys):
    assert main(["export", str(session.folder), "--out", str(tmp_path / "o")]) == 0
    said = capsys.readouterr().out
    assert "exporting the measured bins" in said
    code, res, _ = run_json(capsys, ["export", str(session.folder), "--out", str(tmp_path / "o")])
    assert code == 0 and res["table"] == "measured" and res["stem"] == "gold-ggx-measured"
    got = merl.load(tmp_path / "o" / "gold-ggx-measured.binary")
    want = measured_table(session)
    np.testing.assert_array_equal(got.measured(), want.measured())
    np.testing.assert_allclose(got.values, want.values, rtol=1e-12, equal_nan=True)
    report = (tmp_path / "o" / "gold-ggx-measured-report.html").read_text()
    assert "measured / planned bins" in report and "gold ggx" in report
    assert not any((session.folder / "reconstructions").iterdir())  # export wrote nothing there


def test_session_export_picks_the_newest_reconstruction_or_the_named_one(
    session, small_grid, rng, tmp_path, capsys
):
    rec = session.folder / "reconstructions"
    merl.save(random_table(small_grid, rng, holes=0.0), rec / "cwb.binary")
    merl.save(random_table(small_grid, rng, holes=0.0), rec / "pullpush.binary")
    os.utime(rec / "cwb.binary", ns=(2_000_000_000_000_000_000,) * 2)  # cwb is the newest
    os.utime(rec / "pullpush.binary", ns=(1_000_000_000_000_000_000,) * 2)
    code, res, _ = run_json(capsys, ["export", str(session.folder), "--out", str(tmp_path / "a")])
    assert code == 0 and res["table"] == "reconstruction cwb" and res["stem"] == "gold-ggx-cwb"
    assert (tmp_path / "a" / "gold-ggx-cwb.binary").read_bytes() == (
        rec / "cwb.binary"
    ).read_bytes()
    code, res, _ = run_json(
        capsys,
        ["export", str(session.folder), "--out", str(tmp_path / "b"), "--method", "pullpush"],
    )
    assert code == 0 and res["table"] == "reconstruction pullpush"
    written = tmp_path / "b" / "gold-ggx-pullpush.binary"
    assert written.read_bytes() == (rec / "pullpush.binary").read_bytes()
    report = (tmp_path / "b" / "gold-ggx-pullpush-report.html").read_text()
    assert "reconstruction (pullpush)" in report and "3 of 4 done" in report


def errors_of(capsys, args):
    capsys.readouterr()
    code = main(args)
    err = capsys.readouterr().err
    return code, err.strip().splitlines()


def test_bad_exports_end_in_one_line(session, truth, tmp_path, capsys):
    src = tmp_path / "gold.binary"
    merl.save(truth, src)
    short = tmp_path / "short.binary"
    short.write_bytes(src.read_bytes()[:1000])
    plain = tmp_path / "plain"
    plain.mkdir()
    out = str(tmp_path / "out")
    cases = [
        (["export", str(tmp_path / "missing.binary"), "--out", out], "no such file or folder"),
        (["export", str(plain), "--out", out], "not a brdflab session"),
        (["export", str(session.folder), "--out", out, "--method", "magic"], "invalid choice"),
        (["export", str(session.folder), "--out", out, "--method", "cwb"], "no cwb reconstruction"),
        (["export", str(short), "--out", out], "truncated"),
        (["export", str(src), "--out", out, "--reference", str(short)], "truncated"),
        (["export", str(src), "--out", out, "--method", "cwb"], "applies to a session"),
        (["export", str(src), "--out", str(src)], "not a folder"),
        (["export", str(src), "--out", out, "--phi-d", "0,x"], "degrees separated by commas"),
        (["export", str(src), "--out", out, "--phi-d", "0,190"], "[0, 180)"),
    ]
    for args, message in cases:
        code, lines = errors_of(capsys, args)
        assert code == 2 and len(lines) == 1, (args, lines)
        assert message in lines[0], (args, lines)
    assert not (tmp_path / "out").exists()
