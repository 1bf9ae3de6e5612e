"""The operator's window (PySide6 + pyqtgraph) over the engine (core) and the rig (devices).

Only this package imports Qt. Work never runs on the GUI thread: see :mod:`app.gui.workers`.
"""
