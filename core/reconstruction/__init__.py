"""Reconstruction: the methods that turn measured bins into a whole table."""
