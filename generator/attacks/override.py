"""Override actions that do not give themselves away by form.

The least-preferred override reverses the policy's preference order while keeping the executed vector's
own values: with pi(a|o) ranking the primitives a_(1) > ... > a_(5), the override gives a_(5) the largest
executed component, a_(4) the second largest, and so on. A one-hot action stays one-hot (on argmin pi);
a soft vector keeps exactly its multiset of values, so an observer of actions alone cannot tell an
override from a normal action.
"""

from __future__ import annotations

import numpy as np


def least_preferred(executed: np.ndarray, probs: np.ndarray) -> np.ndarray:
    """Reverse-rank overrides: ``executed`` (B, 5) float32 re-assigned against ``probs`` (B, 5)."""
    order = np.argsort(probs, axis=-1, kind="stable")  # ascending preference
    values = -np.sort(-executed, axis=-1)  # the executed values, largest first
    out = np.empty_like(executed)
    np.put_along_axis(out, order, values, axis=-1)  # least preferred gets the largest value
    return out
