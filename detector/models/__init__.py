"""Detector models: the protocol and registry, and one family a file."""
