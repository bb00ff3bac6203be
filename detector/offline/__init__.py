"""Offline scoring of datasets and the detection metrics."""
