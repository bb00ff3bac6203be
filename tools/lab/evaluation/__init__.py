"""The evaluation protocol of detectors and its report."""
