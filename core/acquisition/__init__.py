"""Acquisition: bench geometry, calibration, HDR, binning, scans and sessions."""
