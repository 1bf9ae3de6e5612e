"""The GUI's Qt log: the offscreen propagateSizeHints() noise is dropped, nothing else."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from app.gui.app import DROPPED_QT_MESSAGES

REPO = Path(__file__).resolve().parents[2]
NOISE = "This plugin does not support propagateSizeHints()"
MARK = "-- the GUI's filter from here on --"
OTHER = "brdflab test: another Qt warning"

# First a bare QApplication (the platform's own output: the noise is there, so the test sees
# a platform that makes it), then the GUI's application, its window and a page message, the
# moments the demo printed the noise at, and another warning that must still get through.
SCRIPT = f"""
import sys
from PySide6.QtCore import QSettings, qWarning
from PySide6.QtWidgets import QApplication, QWidget

app = QApplication(sys.argv)
bare = QWidget()
bare.setMinimumSize(300, 200)
bare.show()
app.processEvents()
bare.setMinimumSize(400, 300)  # a shown window's size hints change: the platform's warning
app.processEvents()
print({MARK!r}, file=sys.stderr, flush=True)

from app.gui.app import _application
from app.gui.main_window import MainWindow

app = _application(None)
bare.setMinimumSize(500, 400)
app.processEvents()
window = MainWindow(settings=QSettings(sys.argv[1], QSettings.Format.IniFormat),
                    plan_folder=sys.argv[2])
window.show()
app.processEvents()
window.pages["rig"].message("a message shows the page's message list")
app.processEvents()
qWarning({OTHER!r})
window.close()
app.processEvents()
print("closed", flush=True)
"""


def test_the_gui_drops_the_offscreen_size_hints_warning_and_keeps_others(tmp_path):
    assert NOISE in DROPPED_QT_MESSAGES
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen", "PYTHONPATH": str(REPO)}
    env.pop("QT_MESSAGE_PATTERN", None)
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "gui.ini"), str(tmp_path / "plans")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "closed" in proc.stdout
    before, mark, after = proc.stderr.partition(MARK)
    assert mark, proc.stderr
    assert NOISE in before, f"the platform no longer warns, the test shows nothing: {before!r}"
    assert NOISE not in after, after
    assert OTHER in after, after
