"""The recent-observation window every black-box model reads, built one way at training and attack time.

For agent i at step t the window holds o_{t-W+1}^i .. o_t^i (oldest first) and a validity mask; steps
before the episode's first (t - W + 1 < 0) are zeros with valid = False. Training windows are built by
pushing each recorded episode through the same :class:`WindowHistory` the attack-time replica keeps, so
the two can never differ.
"""

from __future__ import annotations

import numpy as np


class WindowHistory:
    """Per-agent windows of B concurrent episodes, advanced one step at a time.

    ``observe(i, t, obs)`` records agent i's observation at step t: t = last + 1 shifts the window, t = last
    replaces the newest entry (several calls within one step), anything else is an error (a skipped step
    would silently corrupt the window).
    """

    def __init__(self, obs_sizes: tuple[int, ...], window: int):
        if window < 1:
            raise ValueError(f"window must be at least 1 step, got {window}")
        self.obs_sizes, self.window = tuple(obs_sizes), int(window)
        self.reset(0)

    def reset(self, batch: int) -> None:
        self.batch = int(batch)
        self.buf = [np.zeros((batch, self.window, d), np.float32) for d in self.obs_sizes]
        self.valid = [np.zeros((batch, self.window), bool) for _ in self.obs_sizes]
        self.last = [-1] * len(self.obs_sizes)

    def observe(self, i: int, t: int, obs: np.ndarray) -> None:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != (self.batch, self.obs_sizes[i]):
            raise ValueError(f"agent {i} observation at step {t} has shape {obs.shape}, "
                             f"expected ({self.batch}, {self.obs_sizes[i]})")
        if t == self.last[i] + 1:
            self.buf[i][:, :-1] = self.buf[i][:, 1:].copy()
            self.valid[i][:, :-1] = self.valid[i][:, 1:].copy()
        elif t != self.last[i]:
            raise ValueError(f"black-box history: agent {i} was last seen at step {self.last[i]}, now step {t}; "
                             "the models must see every step of an episode")
        self.buf[i][:, -1] = obs
        self.valid[i][:, -1] = True
        self.last[i] = t

    def get(self, i: int, window: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(window (B, w, obs_i), valid (B, w)) of agent i: its newest ``window`` entries (default all)."""
        w = self.window if window is None else window
        return self.buf[i][:, self.window - w:], self.valid[i][:, self.window - w:]

    def previous(self, i: int) -> np.ndarray:
        """o_{t-1}^i (B, obs_i), or o_t^i where t is the episode's first step (agents start at rest)."""
        if self.window < 2:
            raise ValueError("previous() needs a window of at least 2 steps")
        prev, ok = self.buf[i][:, -2], self.valid[i][:, -2]
        return np.where(ok[:, None], prev, self.buf[i][:, -1])


def episode_windows(obs: list[np.ndarray], window: int) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """For episodes ``obs[i]`` (E, T, obs_i): windows (E, T, W, obs_i), valid (E, T, W) and the previous
    observation (E, T, obs_i) of every agent, through :class:`WindowHistory`."""
    e, t_len = obs[0].shape[:2]
    h = WindowHistory(tuple(o.shape[2] for o in obs), max(window, 2))
    h.reset(e)
    wins = [np.empty((e, t_len, window, o.shape[2]), np.float32) for o in obs]
    valid = [np.empty((e, t_len, window), bool) for _ in obs]
    prev = [np.empty_like(o) for o in obs]
    for t in range(t_len):
        for i, o in enumerate(obs):
            h.observe(i, t, o[:, t])
            wins[i][:, t], valid[i][:, t] = h.get(i, window)
            prev[i][:, t] = h.previous(i)
    return wins, valid, prev
