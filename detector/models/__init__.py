"""Detector models: the protocol (base), the registry, one model a file, and the conformance checks."""
