"""What every page has: a header saying what to do, what is done, what is wrong; and an inline,
non-modal message area (modal boxes would block the operator and the tests alike)."""

from __future__ import annotations

import datetime as _dt

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QFrame,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from ..state import AppState
from ..workers import WorkerPool

#: Header styles by state: something to do, all done, something wrong.
_HEADER_STYLE = {
    "todo": "background:#2b3a55; color:#e8eefc;",
    "busy": "background:#4a3f1c; color:#fff3cf;",
    "done": "background:#1f4a2c; color:#dcf7e3;",
    "error": "background:#5a1f1f; color:#ffe1e1;",
}
_LEVEL_COLOUR = {"info": "#bcd", "warning": "#fc6", "error": "#f77"}


class MessageArea(QWidget):
    """The latest messages of a page, newest first, each with its time; Clear empties it."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.list = QListWidget()
        self.list.setMaximumHeight(84)
        self.list.setWordWrap(True)
        clear = QPushButton("Clear")
        clear.clicked.connect(self.list.clear)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.list, 1)
        lay.addWidget(clear, 0, Qt.AlignmentFlag.AlignTop)
        self.hide()

    def add(self, text: str, level: str = "info") -> None:
        stamp = _dt.datetime.now().strftime("%H:%M:%S")
        item = QListWidgetItem(f"{stamp}  {level.upper() if level != 'info' else ''} {text}")
        item.setForeground(Qt.GlobalColor.white)
        item.setData(Qt.ItemDataRole.UserRole, level)
        item.setBackground(_qcolour(_LEVEL_COLOUR.get(level, "#bcd"), dark=True))
        self.list.insertItem(0, item)
        while self.list.count() > 50:
            self.list.takeItem(self.list.count() - 1)
        self.show()

    def texts(self) -> list[str]:
        return [self.list.item(i).text() for i in range(self.list.count())]


def _qcolour(hex_colour: str, *, dark: bool):
    from PySide6.QtGui import QColor

    c = QColor(hex_colour)
    return c.darker(300) if dark else c


class Page(QWidget):
    """Base of the step pages.

    Subclasses put their widgets in :attr:`body` (a QVBoxLayout) and keep the header current
    with :meth:`set_header`; :meth:`message` reports to the page and the status bar.
    """

    title = "Page"
    #: The header's state changed (todo, busy, done, error): the step list shows it.
    header_changed = Signal(str)

    def __init__(self, state: AppState, pool: WorkerPool, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.state = state
        self.pool = pool
        heading = QLabel(f"<h2>{self.title}</h2>")
        self.header = QLabel()
        self.header.setWordWrap(True)
        self.header.setTextFormat(Qt.TextFormat.RichText)
        self.header.setFrameShape(QFrame.Shape.StyledPanel)
        self.header_state = "todo"
        self.messages = MessageArea()
        outer = QVBoxLayout(self)
        outer.addWidget(heading)
        outer.addWidget(self.header)
        outer.addWidget(self.messages)
        self.body = QVBoxLayout()
        outer.addLayout(self.body, 1)

    def set_header(self, text: str, state: str = "todo") -> None:
        """``state``: ``todo`` (what to do), ``busy``, ``done`` (what is done), ``error``."""
        self.header_state = state
        self.header.setText(text)
        self.header.setStyleSheet(f"QLabel {{ {_HEADER_STYLE[state]} padding: 8px; }}")
        self.header_changed.emit(state)

    def message(self, text: str, level: str = "info") -> None:
        self.messages.add(text, level)
        self.state.say(text, level)

    def error(self, err: BaseException | str, what: str = "") -> None:
        """Show a device's or worker's error as a message (never a traceback dialog)."""
        text = str(err) or type(err).__name__
        self.message(f"{what}: {text}" if what else text, "error")

    def on_shown(self) -> None:
        """Called when the step list selects this page (refresh what may have changed)."""

    def shutdown(self) -> None:
        """Stop the page's timers before the window joins the workers."""
