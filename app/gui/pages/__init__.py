"""The six steps of a measurement, one page each (see :mod:`app.gui.main_window`)."""
