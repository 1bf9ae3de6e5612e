"""A main window for the GUI tests: settings in tmp, shown offscreen."""

from __future__ import annotations

from PySide6.QtCore import QSettings

from app.gui.main_window import MainWindow


def make_window(qtbot, tmp_path, *, plan_folder: str = "plans", clock=None) -> MainWindow:
    """A shown main window whose settings and plan folder live under ``tmp_path``."""
    settings = QSettings(str(tmp_path / "gui.ini"), QSettings.Format.IniFormat)
    w = MainWindow(
        rig="sim-small", settings=settings, plan_folder=str(tmp_path / plan_folder), clock=clock
    )
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    return w
