"""Metrics, calibration, studies and reports."""
