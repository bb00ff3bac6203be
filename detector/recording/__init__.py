"""Rerun recordings of flagged episodes, and reading them back."""
