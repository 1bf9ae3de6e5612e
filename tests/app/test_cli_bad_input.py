"""Bad input on the command line: hand-edited sessions and calibrations, broken files, kills.

Issue #5: "a corrupt or missing raw file, a truncated EXR, a session folder edited by hand, an
unknown schema version, a plan that does not match the grid" each end in one line naming the
problem (exit 2, no traceback) on every command that reads a session — ``scan --resume``,
``rebin``, ``reconstruct``, ``export`` — and lose nothing. One tiny scan (five arm angles of
:mod:`tests.app.sim_plan`) is the source; each case edits a copy of it.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from app.cli.main import main
from core import plans
from core.acquisition.calibration.files import read_calibration, write_calibration
from core.acquisition.session import Session
from core.grid import Grid
from core.output import export as export_mod

from ..files import dead_pid
from . import sim_plan
from .cli_run import scan_args


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A finished scan of the tiny plan, its calibration as a file, and the plan file."""
    root = tmp_path_factory.mktemp("bad-input")
    plan = root / "tiny.npz"
    sim_plan.tiny_plan().save(plan)
    folder = root / "whole"
    assert main(scan_args(plan, folder)) == 0
    cal = write_calibration(root / "cal.json", read_calibration(folder))
    return folder, cal, plan


def paused_copy(source_folder, dst, *, keep=3):
    """A copy of the session as a kill after ``keep`` arm angles would leave it (paused)."""
    shutil.copytree(source_folder, dst)
    journal = dst / "journal.jsonl"
    journal.write_text("".join(journal.read_text().splitlines(keepends=True)[:keep]))
    edit_info(dst, state="paused")
    return dst


def edit_info(folder, **fields):
    path = folder / "session.json"
    info = json.loads(path.read_text())
    info.update(fields)
    path.write_text(json.dumps(info))


def edit_journal(folder, line, **fields):
    path = folder / "journal.jsonl"
    lines = path.read_text().splitlines()
    entry = json.loads(lines[line])
    entry.update(fields)
    lines[line] = json.dumps(entry)
    path.write_text("\n".join(lines) + "\n")


def one_line_error(capsys, args) -> str:
    capsys.readouterr()
    code = main(args)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    # Setup steps (``connecting rig sim-small…``) may come first; the error is the one last line.
    lines = err.splitlines()
    assert lines[-1].startswith("brdflab: error: "), err
    assert sum("error" in line for line in lines) == 1 and "Traceback" not in err, err
    return lines[-1]


def commands(folder, tmp_path, cal):
    """The four commands that read a session, each writing somewhere new."""
    return {
        "resume": ["scan", "--rig", "sim-small", "--session", str(folder), "--instant", "--resume"],
        "rebin": ["rebin", str(folder), "--calibration", str(cal), "--out", str(tmp_path / "rb")],
        "reconstruct": [
            "reconstruct",
            str(folder),
            "--method",
            "pullpush",
            "--out",
            str(tmp_path / "x.binary"),
        ],
        "export": ["export", str(folder), "--out", str(tmp_path / "export")],
    }


def _schema(f):
    edit_info(f, schema=2)


def _bad_json(f):
    p = f / "session.json"
    p.write_text(p.read_text()[:-20])


def _no_bench(f):
    info = json.loads((f / "session.json").read_text())
    del info["bench"]
    (f / "session.json").write_text(json.dumps(info))


def _plan_grid(f):
    plans.dense(Grid(8, 8, 16)).save(f / "plan.npz")


def _raw_missing(f):
    (f / "raw" / "a0001_0.dng").unlink()


HAND_EDITS = {
    "unknown schema": (_schema, "session schema 2; this brdflab reads 1"),
    "broken JSON": (_bad_json, "session.json: not valid JSON (line"),
    "a key removed": (_no_bench, "session.json: missing bench"),
    "plan not an object": (lambda f: edit_info(f, plan="dense"), "plan: expected a JSON object"),
    "angles as text": (
        lambda f: edit_info(f, angles_deg=["a", "b"]),
        'angles_deg: expected finite numbers, got "a"',
    ),
    "no exposures": (lambda f: edit_info(f, exposures_s=None), "exposures_s: expected a list"),
    "zero exposure": (
        lambda f: edit_info(f, exposures_s=[0.01, 0]),
        "exposures_s: expected positive numbers, got 0",
    ),
    "material as text": (lambda f: edit_info(f, material="gold"), "material: expected a JSON"),
    "rig as text": (lambda f: edit_info(f, rig="sim-small"), "rig: expected a JSON object"),
    "binning not a number": (
        lambda f: edit_info(f, binning={"min_cos": "x"}),
        "binning.min_cos: expected finite numbers",
    ),
    "plan on another grid": (_plan_grid, "plan is on a 8x8x16 grid, the session on 16x16x32"),
    "grid edited": (lambda f: edit_info(f, grid=[8, 8, 16]), "the session on 8x8x16"),
    "journal index out of range": (
        lambda f: edit_journal(f, 1, index=99),
        "line 2: arm-angle index 99 is not one of the session's 0..4",
    ),
    "journal angle as text": (
        lambda f: edit_journal(f, 1, actual_deg="x"),
        'line 2: actual_deg: expected finite numbers, got "x"',
    ),
    "raw file missing": (_raw_missing, "line 2 names raw/a0001_0.dng, which is missing"),
}


@pytest.mark.parametrize("case", sorted(HAND_EDITS))
def test_a_broken_session_is_one_line_on_every_command(case, source, tmp_path, capsys):
    folder = paused_copy(source[0], tmp_path / "s")
    edit, expected = HAND_EDITS[case]
    edit(folder)
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    for name, args in commands(folder, tmp_path, source[1]).items():
        err = one_line_error(capsys, args)
        assert expected in err, (name, err)
    # Nothing lost or changed, and no command left a half-written output behind.
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before
    assert not (tmp_path / "rb").exists() and not (tmp_path / "x.binary").exists()
    assert not (tmp_path / "export").exists() or not any((tmp_path / "export").iterdir())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_truncated_exr_stops_rebin_and_leaves_no_target(source, tmp_path, capsys):
    folder = paused_copy(source[0], tmp_path / "s")
    exr = folder / "hdr" / "a0001.exr"
    exr.write_bytes(exr.read_bytes()[:4000])
    err = one_line_error(
        capsys,
        ["rebin", str(folder), "--calibration", str(source[1]), "--out", str(tmp_path / "rb")],
    )
    assert "a0001.exr: not a readable EXR image" in err
    assert not (tmp_path / "rb").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["s"]  # no staging left either


def test_a_corrupt_samples_file_is_named(source, tmp_path, capsys):
    folder = paused_copy(source[0], tmp_path / "s")
    (folder / "samples" / "a0001.npz").write_bytes(b"PK\x03\x04 not a zip")
    for name in ("reconstruct", "export", "resume"):
        err = one_line_error(capsys, commands(folder, tmp_path, source[1])[name])
        assert "samples/a0001.npz: not a samples file" in err, (name, err)


def test_a_corrupt_raw_of_the_unfinished_angle_is_measured_again(source, tmp_path, capsys):
    """A kill mid-bracket can leave a torn DNG of the angle it was on: resume redoes it."""
    folder = paused_copy(source[0], tmp_path / "s")
    torn = folder / "raw" / "a0003_0.dng"
    torn.write_bytes(b"II*\x00 torn")
    assert main(commands(folder, tmp_path, source[1])["resume"]) == 0
    s = Session.open(folder)
    assert s.state == "finished" and sorted(s.finished()) == list(range(5))
    assert torn.stat().st_size > 10_000  # rewritten whole
    a = np.load(source[0] / "bins.npz")["bins"]
    np.testing.assert_array_equal(np.load(folder / "bins.npz")["bins"], a)


def test_resume_refuses_another_bracket_instead_of_ignoring_it(source, tmp_path, capsys):
    folder = paused_copy(source[0], tmp_path / "s")
    resume = commands(folder, tmp_path, source[1])["resume"]
    for asked in ("auto", "0.01,0.1"):
        err = one_line_error(capsys, [*resume, "--exposures", asked])
        assert "a resumed session keeps its bracket (0.001,0.004,0.016,0.064,0.25 s)" in err
    assert Session.open(folder).state == "paused"
    # A metered session refuses the rig's ladder asked for by name, which once was the
    # option's default and so went unnoticed.
    info = json.loads((folder / "session.json").read_text())
    (folder / "session.json").write_text(json.dumps({**info, "exposure_mode": "auto"}))
    err = one_line_error(capsys, [*resume, "--exposures", "ladder"])
    assert "a resumed session keeps its bracket (auto); resume without --exposures" in err
    assert Session.open(folder).state == "paused"


def test_resume_accepts_the_ladder_by_name_when_it_is_the_sessions(source, tmp_path, capsys):
    folder = paused_copy(source[0], tmp_path / "s")
    resume = commands(folder, tmp_path, source[1])["resume"]
    assert main([*resume, "--exposures", "ladder"]) == 0
    assert Session.open(folder).state == "finished"


# -- calibration files edited by hand ----------------------------------------------------------


def _cal_edits(cal_path):
    good = json.loads(cal_path.read_text())
    no_sphere = {k: v for k, v in good.items() if k != "sphere"}
    return {
        "broken JSON": (cal_path.read_text()[:-15], "not valid JSON (line"),
        "a key removed": (json.dumps(no_sphere), "bad rig calibration (missing key 'sphere')"),
        "unknown schema": (json.dumps({**good, "schema": 9}), "unknown calibration schema 9"),
        "not an object": ("[1, 2]", "not a rig calibration (a JSON object expected)"),
        "another rig": (
            json.dumps({**good, "rig": "bench2"}),
            "this calibration is of rig 'bench2', not 'sim-small'",
        ),
    }


def test_a_hand_edited_calibration_is_one_line(source, tmp_path, capsys):
    folder, cal_path, plan = source
    for case, (text, expected) in _cal_edits(cal_path).items():
        bad = tmp_path / f"{case.replace(' ', '-')}.json"
        bad.write_text(text)
        runs = {
            "scan": scan_args(plan, tmp_path / "new", "--calibration", str(bad)),
            "rebin": [
                "rebin",
                str(folder),
                "--calibration",
                str(bad),
                "--out",
                str(tmp_path / "r"),
            ],
            "calibrate": [
                "calibrate",
                "--rig",
                "sim-small",
                "--out",
                str(tmp_path / "c.json"),
                "--intrinsics",
                str(bad),
                "--instant",
            ],
        }
        for name, args in runs.items():
            err = one_line_error(capsys, args)
            assert expected in err, (case, name, err)
            assert str(bad) in err, (case, name, err)  # the file is named
        assert not (tmp_path / "new").exists() and not (tmp_path / "r").exists()
        assert not (tmp_path / "c.json").exists()


# -- kills ---------------------------------------------------------------------------------------


def test_resume_after_a_kill_during_calibration_says_what_to_do(source, tmp_path, capsys):
    """The runner calibrates before it creates the session; a kill -9 then leaves only the
    hidden staging folder. --resume says so, and the plain command starts afresh."""
    folder = tmp_path / "s"
    stale = tmp_path / ".s.calibrating-abc123"
    (stale / "raw").mkdir(parents=True)
    (stale / "raw" / "sphere_0.dng").write_bytes(b"torn")
    args = commands(folder, tmp_path, source[1])["resume"]
    err = one_line_error(capsys, args)
    assert "stopped while calibrating" in err and "without --resume" in err
    # The plain command (calibrating again) starts afresh and clears the stale folder.
    assert main([*args[:-1], "--plan", str(source[2])]) == 0
    assert Session.open(folder).state == "finished"
    assert not stale.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["s"]


def test_export_killed_midway_leaves_no_partial_set(source, tmp_path, monkeypatch, capsys):
    target = tmp_path / "export"
    target.mkdir()
    (target / "earlier.txt").write_text("kept")

    def killed(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(export_mod, "write_report", killed)  # the last step
    capsys.readouterr()
    assert main(["export", str(source[0]), "--out", str(target)]) == 130
    assert [p.name for p in target.iterdir()] == ["earlier.txt"]


def test_staging_a_kill_left_is_swept_by_the_next_export_and_rebin(source, tmp_path, capsys):
    # A kill -9 mid-export or mid-rebin leaves its hidden staging folder; the next run of
    # the same target removes it (its owner's process id, in the name, is gone).
    dead = dead_pid()
    target = tmp_path / "export"
    stale_export = target / f".brdf.export-{dead}-abc"
    stale_rebin = tmp_path / f".rb.rebin-{dead}-abc"
    for stale in (stale_export, stale_rebin):
        stale.mkdir(parents=True)
        (stale / "torn.binary").write_bytes(b"torn")
    capsys.readouterr()
    assert main(["export", str(source[0]), "--out", str(target), "--name", "brdf"]) == 0
    assert not stale_export.exists() and not list(target.glob(".*"))
    assert (target / "brdf.binary").is_file()
    out = tmp_path / "rb"
    assert main(["rebin", str(source[0]), "--calibration", str(source[1]), "--out", str(out)]) == 0
    assert not stale_rebin.exists() and sorted(p.name for p in tmp_path.iterdir()) == [
        "export",
        "rb",
    ]


def test_rebin_killed_midway_leaves_no_target(source, tmp_path, monkeypatch):
    from app.cli import output

    calls = []

    def killed(self, done, total, *a, **k):
        calls.append(done)
        if done == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(output.Output, "progress", killed)
    out = tmp_path / "rb"
    args = ["rebin", str(source[0]), "--calibration", str(source[1]), "--out", str(out)]
    assert main(args) == 130
    assert calls == [1, 2]
    assert list(tmp_path.iterdir()) == []
