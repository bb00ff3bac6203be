"""The interpreter's thread switch interval in the live detector's process.

CPython hands the GIL from a thread that holds it (the loop decoding, windowing, scoring in Python) to one that
waits for it (Zenoh's callback thread with the next message) only every ``sys.getswitchinterval()`` seconds,
5 ms by default: a message that arrives while the loop runs Python code can wait that long before it is even
queued. ``MARLGUARD_SWITCH_INTERVAL_MS`` sets the interval for `marlguard detect` (unset: Python's default);
tools/lab/bench/latency.py measures it against the default in one run.
"""

from __future__ import annotations

import os
import sys


def apply_switch_interval() -> float:
    """Sets the switch interval from the environment, when it names one; returns the interval in force (s)."""
    ms = os.environ.get("MARLGUARD_SWITCH_INTERVAL_MS")
    if ms:
        sys.setswitchinterval(float(ms) / 1e3)
    return sys.getswitchinterval()
