"""Start the GUI: the QApplication and the main window."""

from __future__ import annotations

import os
import sys

from core.errors import BrdflabError

#: Qt messages the GUI drops, exactly as Qt words them. Platform plugins that cannot pass a
#: window's size hints on to a window manager (offscreen, which the demo and CI run on) warn so
#: each time a top-level window is shown or resized: nothing the operator can act on.
DROPPED_QT_MESSAGES = frozenset({"This plugin does not support propagateSizeHints()"})

#: The message handler :func:`install_qt_message_filter` replaced (None: Qt's own).
_previous_handler = None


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


def _qt_message(mode, context, message: str) -> None:
    """Qt's message handler: :data:`DROPPED_QT_MESSAGES` dropped, every other message passed
    on to the handler that was there before (Qt's own writes it to stderr as formatted)."""
    if message in DROPPED_QT_MESSAGES:
        return
    if _previous_handler is not None:
        _previous_handler(mode, context, message)
        return
    from PySide6.QtCore import qFormatLogMessage

    sys.stderr.write(qFormatLogMessage(mode, context, message) + "\n")
    sys.stderr.flush()


def install_qt_message_filter() -> None:
    """Drop :data:`DROPPED_QT_MESSAGES` from Qt's log, keeping every other message."""
    global _previous_handler
    from PySide6.QtCore import qInstallMessageHandler

    previous = qInstallMessageHandler(_qt_message)
    if previous is not _qt_message:  # installed again: keep the handler it first replaced
        _previous_handler = previous


def _application(argv: list[str] | None):
    from PySide6.QtWidgets import QApplication

    from .main_window import icon

    if os.environ.get("QT_QPA_PLATFORM") == "offscreen":  # the one platform that says it
        install_qt_message_filter()
    app = QApplication.instance() or QApplication(argv or [sys.argv[0]])
    app.setOrganizationName("brdflab")
    app.setApplicationName("brdflab")
    app.setWindowIcon(icon())
    return app


def run(*, rig: str = "sim", session: str | None = None, argv: list[str] | None = None) -> int:
    """Open the window and run the event loop; the exit status of the loop."""
    _check_display()
    from .main_window import MainWindow

    app = _application(argv)
    window = MainWindow(rig=rig, session=session)
    window.show()
    return int(app.exec())


def run_demo(
    *,
    rig: str = "sim",
    screenshots: str,
    session: str,
    timeout_s: float | None = None,
    log=None,
    argv: list[str] | None = None,
    measure=None,
) -> dict:
    """Drive the window through a simulated session (:mod:`app.gui.demo`); what it made.

    Raises :class:`app.gui.demo.DemoError` (a :class:`BrdflabError`) when a step fails.
    """
    _check_display()
    from . import demo

    _application(argv)
    kw = {} if timeout_s is None else {"timeout_s": timeout_s}
    return demo.run_demo(
        rig=rig, screenshots=screenshots, session=session, log=log, measure=measure, **kw
    )
