"""Which agent a per-agent score blames: the monitored agent with the highest score, nobody on a tie.

With s_i,t the per-agent scores of a window and M the monitored agents (the team's good agents: deception's
adversary is the opponent, never blamed),

    blamed_t = argmax_{i in M} s_i,t     if that maximum is attained by exactly one i in M,
    blamed_t = NO_AGENT (-1)             otherwise (a tie, or no finite score),

so a tie never goes to the lowest index (agent 0 is the compromised agent of spread's tests and the
adversary of deception's).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from marlguard.streams.records import NO_AGENT


def blame(scores: np.ndarray, agents: Sequence[int]) -> np.ndarray:
    """(R,) int64 blamed agents of ``scores`` (R, len(agents)) per-agent scores, column j the score of
    environment agent ``agents[j]`` (pass the monitored agents' columns only)."""
    s = np.asarray(scores, np.float64)
    agents = np.asarray(agents, np.int64)
    if not len(s):
        return np.zeros(0, np.int64)
    top = s.max(axis=1, keepdims=True)
    unique = ((s == top).sum(axis=1) == 1) & np.isfinite(top[:, 0])
    return np.where(unique, agents[s.argmax(axis=1)], NO_AGENT).astype(np.int64)
