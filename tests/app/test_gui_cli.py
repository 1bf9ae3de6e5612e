"""``brdflab gui`` and plain ``brdflab``: they open the window (the event loop is faked)."""

from __future__ import annotations

import pytest

from app.cli.main import main


@pytest.fixture
def opened(monkeypatch):
    calls = []
    monkeypatch.setattr("app.gui.app.run", lambda **kw: calls.append(kw) or 0)
    return calls


def test_plain_brdflab_opens_the_gui_on_the_simulated_rig(opened):
    assert main([]) == 0
    assert opened == [{"rig": "sim", "session": None}]


def test_gui_takes_a_rig_file_and_a_session(opened, tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text("")
    assert main(["gui", "--rig", str(rig), "--session", str(tmp_path)]) == 0
    assert opened == [{"rig": str(rig), "session": str(tmp_path)}]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["gui", "--rig", "missing.toml"], "rig file not found"),
        (["gui", "--session", "/nonexistent/session"], "no such session folder"),
    ],
)
def test_bad_arguments_end_in_one_line(opened, capsys, args, message):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert opened == []
