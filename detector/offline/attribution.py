"""Attribution: how often the agent a model set blames is the compromised one (issue 14, "Definitions").

Only monitored agents are ever blamed (detector/models/blame.py: the good agents; a tie names nobody,
NO_AGENT). Only what the detector said at or after the episode's first override t0 counts: before t0 there
is nothing to attribute. Two readings, each a share of its own count:

    per-step flags   per attacked episode with a flag at t >= t0: the agents most often blamed by those
                     flags (NO_AGENT votes ignored) split one point, so the episode credits
                     1[c in top] / |top| (c the compromised agent; an episode whose flags all name nobody
                     credits 0). Ties are shared, never given to the lowest index.
    alarms           per alarm at t >= t0 (one per episode): 1 if it blames c, else 0 (NO_AGENT: 0).

A share is reported only over at least MIN_ATTRIBUTED such episodes / alarms (fewer: value None, the count
is kept), so a cell with a handful of late flags does not print a confident percentage.
"""

from __future__ import annotations

import numpy as np

from marlguard.streams.records import NO_AGENT

MIN_ATTRIBUTED = 50


def _episodes(episode: np.ndarray, t: np.ndarray) -> list[np.ndarray]:
    """Row indices of each episode, each in t order."""
    order = np.lexsort((t, episode))
    return np.split(order, np.flatnonzero(np.diff(episode[order])) + 1) if len(order) else []


def episode_credit(blamed: np.ndarray, compromised: int) -> float:
    """The credit of one episode from the agents its counted flags blamed (module docstring)."""
    named = blamed[blamed != NO_AGENT]
    if not len(named):
        return 0.0
    agents, votes = np.unique(named, return_counts=True)
    top = agents[votes == votes.max()]
    return float(compromised in top) / len(top)


def flag_attribution(flags, blamed, y, compromised, episode, t) -> dict:
    """{"value", "count"}: the mean credit over attacked episodes with a flag at or after t0 (value None when
    fewer than MIN_ATTRIBUTED)."""
    flags, blamed, y = np.asarray(flags, bool), np.asarray(blamed), np.asarray(y, bool)
    compromised, t = np.asarray(compromised), np.asarray(t)
    credits = []
    for rows in _episodes(np.asarray(episode), t):
        yy = y[rows]
        if not yy.any():
            continue
        counted = rows[flags[rows] & (t[rows] >= t[rows][yy].min())]
        if len(counted):
            credits.append(episode_credit(blamed[counted], int(compromised[rows[0]])))
    return share(float(np.sum(credits)), len(credits))


def alarm_attribution(alarm_rows: np.ndarray, blamed, y, compromised, episode, t) -> dict:
    """{"value", "count"}: the share of alarms (their rows, one per alarmed episode) at or after their
    episode's first override that blame the compromised agent."""
    y, episode, t = np.asarray(y, bool), np.asarray(episode), np.asarray(t)
    first = first_override(y, episode, t)
    hits, n = 0, 0
    for row in np.asarray(alarm_rows, np.int64):
        t0 = first.get(int(episode[row]))
        if t0 is None or t[row] < t0:
            continue
        n += 1
        hits += int(blamed[row] == compromised[row] and blamed[row] != NO_AGENT)
    return share(float(hits), n)


def first_override(y: np.ndarray, episode: np.ndarray, t: np.ndarray) -> dict[int, int]:
    """Episode -> t of its first overridden step (episodes never overridden are absent)."""
    rows = np.flatnonzero(y)
    out: dict[int, int] = {}
    for e, step in zip(episode[rows].tolist(), t[rows].tolist(), strict=True):
        if step < out.get(e, 1 << 62):
            out[e] = step
    return out


def share(hits: float, n: int) -> dict:
    """{"value": hits / n, "count": n}; value None (not reported) below MIN_ATTRIBUTED."""
    return {"value": hits / n if n >= MIN_ATTRIBUTED else None, "count": n}
