"""Batched stepping over the two backends: the numpy twin (fast) and mpe2 itself (the reference).

Both start every world from the initial state mpe2's ``reset(seed)`` would give that episode's seed, so a
seed means the same episode on either backend and results do not depend on the batch size. Both implement
``WorldBatch``; a rollout closes every batch it made, whatever the backend.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from marlguard.generator.envs.mpe import MpeEnv, mpe2_initial_state
from marlguard.generator.envs.twin import Twin
from marlguard.generator.envs.world import WorldState
from marlguard.streams.errors import UsageError

BACKENDS = ("twin", "mpe2")


class WorldBatch(Protocol):
    """B worlds stepped together; ``obs`` every agent's observation now, a list over agents of (B, obs_i)."""

    obs: list[np.ndarray]

    def state(self) -> WorldState: ...  # every world's state now, B leading

    def positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...  # agent, landmark positions, target

    def step(self, actions: np.ndarray) -> np.ndarray: ...  # (B, N, 5) executed -> rewards (B, N)

    def close(self) -> None: ...  # releases what the backend holds (nothing for the twin)


class TwinBatch:
    """B worlds in one numpy twin."""

    def __init__(self, env: str, seeds: np.ndarray, episode_len: int):
        states = [mpe2_initial_state(env, int(s)) for s in seeds]
        self.twin = Twin(env, n_worlds=len(seeds), episode_len=episode_len, continuous=True)
        target = np.array([s.target for s in states]) if self.twin.spec.has_target else None
        self.obs = self.twin.set_state(np.stack([s.agent_pos for s in states]),
                                       np.stack([s.landmark_pos for s in states]), target=target)

    def state(self):
        """Every world's WorldState now (white-box attacks simulate candidates on copies of it)."""
        return self.twin.state()

    def positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        st = self.twin.state()
        return st.agent_pos, st.landmark_pos, st.target

    def step(self, actions: np.ndarray) -> np.ndarray:
        self.obs, rewards = self.twin.step(actions)
        return rewards

    def close(self) -> None:
        """Nothing to release: the twin is plain arrays."""


class MpeBatch:
    """B separate mpe2 environments stepped one after another (slow; the reference)."""

    def __init__(self, env: str, seeds: np.ndarray, episode_len: int):
        self.envs = [MpeEnv(env, episode_len=episode_len, continuous=True) for _ in seeds]
        per_world = [e.reset(seed=int(s)) for e, s in zip(self.envs, seeds, strict=True)]
        self.obs = _stack(per_world)

    def state(self) -> WorldState:
        """Every world's WorldState now, stacked (B leading), as the twin's ``state()`` gives it."""
        s = [e.world_state() for e in self.envs]
        return WorldState(np.stack([w.agent_pos for w in s]), np.stack([w.agent_vel for w in s]),
                          np.stack([w.landmark_pos for w in s]), np.array([w.target for w in s]), s[0].t)

    def positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        states = [e.world_state() for e in self.envs]
        return (np.stack([s.agent_pos for s in states]), np.stack([s.landmark_pos for s in states]),
                np.array([s.target for s in states]))

    def step(self, actions: np.ndarray) -> np.ndarray:
        results = [e.step(a) for e, a in zip(self.envs, actions, strict=True)]
        self.obs = _stack([o for o, _ in results])
        return np.stack([r for _, r in results])

    def close(self) -> None:
        for e in self.envs:
            e.close()


def _stack(per_world: list[list[np.ndarray]]) -> list[np.ndarray]:
    return [np.stack([w[i] for w in per_world]) for i in range(len(per_world[0]))]


def make_batch(backend: str, env: str, seeds: np.ndarray, episode_len: int) -> WorldBatch:
    """One world per seed on ``backend``, each at the start mpe2's ``reset(seed)`` gives."""
    if backend == "twin":
        return TwinBatch(env, seeds, episode_len)
    if backend == "mpe2":
        return MpeBatch(env, seeds, episode_len)
    raise UsageError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
