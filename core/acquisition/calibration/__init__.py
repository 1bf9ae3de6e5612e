"""Calibration of a sphere rig: the procedure that photographs it, the fits, the file."""
