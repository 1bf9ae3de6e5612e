"""Shipped rig configurations, icons and small data."""
