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
    return by_order(executed, np.argsort(probs, axis=-1, kind="stable"))  # least preferred first


def rerank(executed: np.ndarray, preference: np.ndarray) -> np.ndarray:
    """The executed values re-assigned by ``preference`` (B, 5): the most preferred primitive gets the largest
    executed component, the next one the second largest, ... (``least_preferred`` = rerank by -pi)."""
    return by_order(executed, np.argsort(-preference, axis=-1, kind="stable"))


def by_order(executed: np.ndarray, order: np.ndarray) -> np.ndarray:
    """The executed values re-assigned by ``order`` (B, 5), the primitives most preferred first: order[:, 0]
    gets the largest executed component, order[:, 1] the second largest, ..."""
    values = -np.sort(-executed, axis=-1)
    out = np.empty_like(executed)
    np.put_along_axis(out, order, values, axis=-1)
    return out


def top_swaps(executed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The counterfactual candidates in the policy's own format: for each primitive k, the executed vector
    with its largest component swapped with component k, so k gets the largest value and the multiset of
    values is unchanged.

    Returns (candidates (5, B, 5), differs (5, B) bool). Candidate argmax(a) is the executed action itself
    (the reference of the counterfactual KL); ``differs`` is False for it and for any swap of equal values.
    """
    b = executed.shape[0]
    top = np.argmax(executed, axis=-1)
    rows = np.arange(b)
    cands = np.repeat(executed[None], 5, axis=0)
    for k in range(5):
        cands[k, rows, k] = executed[rows, top]
        cands[k, rows, top] = executed[:, k]
    differs = np.any(cands != executed[None], axis=-1)
    return cands, differs
