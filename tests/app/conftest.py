"""App tests: Qt draws offscreen (set before anything imports Qt), settings stay in tmp."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import pytest

from . import sim_plan


@pytest.fixture(scope="session")
def tiny_plan(tmp_path_factory):
    """The small sim-rig plan (:mod:`tests.app.sim_plan`) as a file, for ``--plan``."""
    path = tmp_path_factory.mktemp("plans") / "tiny.npz"
    sim_plan.tiny_plan().save(path)
    return path


@pytest.fixture
def window(qtbot, tmp_path):
    """A shown main window (:func:`tests.app.gui_window.make_window`), closed afterwards."""
    from .gui_window import make_window  # Qt only for the tests that ask for a window

    w = make_window(qtbot, tmp_path)
    yield w
    w.close()
