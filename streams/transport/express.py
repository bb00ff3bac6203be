"""Whether record publishers are declared ``express``: Zenoh then sends each put at once instead of letting
the transport batch it with the puts that follow (zenoh-python: ``declare_publisher(..., express=True)``).

Off by default; ``MARLGUARD_EXPRESS=1`` declares them express (measured both ways in one run by
tools/lab/bench/latency.py and `marlguard bench --only lanes`: detector/RESULTS.md, two lanes). Read at each
declaration, so a test or benchmark can switch it per publisher.
"""

from __future__ import annotations

import os


def express() -> bool:
    return os.environ.get("MARLGUARD_EXPRESS", "0") == "1"
