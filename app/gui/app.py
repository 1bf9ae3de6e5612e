"""Start the GUI: the QApplication and the main window."""

from __future__ import annotations

import os
import sys

from core.errors import BrdflabError


def _check_display() -> None:
    # Without a display Qt aborts the whole process; say what to do instead.
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY")
        or os.environ.get("WAYLAND_DISPLAY")
        or os.environ.get("QT_QPA_PLATFORM")
    ):
        raise BrdflabError(
            "no display for the GUI (DISPLAY and WAYLAND_DISPLAY unset); "
            "set QT_QPA_PLATFORM=offscreen to run it headless, or use the command-line tools"
        )


def run(*, rig: str = "sim", session: str | None = None, argv: list[str] | None = None) -> int:
    """Open the window and run the event loop; the exit status of the loop."""
    _check_display()
    from PySide6.QtWidgets import QApplication

    from .main_window import MainWindow, icon

    app = QApplication.instance() or QApplication(argv or [sys.argv[0]])
    app.setOrganizationName("brdflab")
    app.setApplicationName("brdflab")
    app.setWindowIcon(icon())
    window = MainWindow(rig=rig, session=session)
    window.show()
    return int(app.exec())
