"""Analytic BRDF models."""
