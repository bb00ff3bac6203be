"""A numpy ring buffer of joint transitions (o, a, r, o', d) for MADDPG, filled B worlds at a time.

Each row is one world-step: every agent's observation concatenated (float32), every agent's executed action
(N x 5, float32), every agent's reward (N, float32) and the next joint observation. Once ``capacity`` rows are
stored, the oldest are overwritten. Sampling is uniform with replacement over the stored rows.
Episodes are truncated at a fixed length and never terminate, so no done flag is kept: the target always
bootstraps, y = r + d Q'(o', a'), with d the row's discount (gamma for one-step rows; gamma^k for an n-step row
whose return r = sum_{j<k} gamma^j r_{t+j} stops k <= n steps later, k < n only at the episode's end).
"""

from __future__ import annotations

import numpy as np


class ReplayBuffer:
    """Fixed-size ring buffer; ``add`` takes a batch of rows, ``sample`` returns numpy arrays."""

    def __init__(self, capacity: int, obs_dim: int, n_agents: int, n_actions: int = 5):
        self.capacity = int(capacity)
        self.obs = np.zeros((self.capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((self.capacity, obs_dim), dtype=np.float32)
        self.act = np.zeros((self.capacity, n_agents * n_actions), dtype=np.float32)
        self.rew = np.zeros((self.capacity, n_agents), dtype=np.float32)
        self.disc = np.zeros(self.capacity, dtype=np.float32)
        self.size = 0
        self.pos = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray, disc) -> None:
        """Store B rows: obs/next_obs (B, obs_dim), act (B, N*5) or (B, N, 5), rew (B, N), disc (B,) or scalar."""
        b = obs.shape[0]
        if b > self.capacity:
            raise ValueError(f"batch of {b} rows exceeds the capacity {self.capacity}")
        idx = (self.pos + np.arange(b)) % self.capacity
        self.obs[idx] = obs
        self.next_obs[idx] = next_obs
        self.act[idx] = act.reshape(b, -1)
        self.rew[idx] = rew
        self.disc[idx] = disc
        self.pos = int((self.pos + b) % self.capacity)
        self.size = min(self.size + b, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator):
        """(obs, act, rew, next_obs, disc) of ``batch`` rows drawn uniformly with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        idx = rng.integers(0, self.size, size=batch)
        return self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx], self.disc[idx]
