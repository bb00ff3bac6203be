"""Reconnaissance: what a black-box attacker records while it watches the clean team play.

Episode k of a reconnaissance run uses the seed ``first + k`` of a named slice of the ``reconnaissance``
range (by default ``reconnaissance/fit``, whose index 0 is the range's first seed); only the per-agent
observations o_t^i and the executed actions a_t^i (as the run's execution mode executes them) are kept (no rewards, no world state, no policy values).
Training and held-out episodes are disjoint blocks of episode indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams.progress import Progress, as_progress
from marlguard.streams.seeds import SeedRange, seed_range


@dataclass
class ReconData:
    """``obs[i]`` (E, T, obs_i) float32 and ``actions`` (E, T, N, 5) float32 of E clean episodes;
    ``first`` the index of the first episode in the reconnaissance seed range; ``execution`` the mode the
    team ran under."""

    env: str
    team_id: str
    obs: list[np.ndarray]
    actions: np.ndarray
    first: int = 0
    execution: str = DEFAULT_EXECUTION

    @property
    def episodes(self) -> int:
        return self.actions.shape[0]

    @property
    def length(self) -> int:
        return self.actions.shape[1]

    @property
    def seeds(self) -> np.ndarray:
        r = seed_range("reconnaissance")
        return np.array([r.seed(self.first + k) for k in range(self.episodes)], dtype=np.int64)

    def split(self, held_out: int) -> tuple[ReconData, ReconData]:
        """(first E - held_out episodes, last held_out episodes): disjoint seeds."""
        if not 0 < held_out < self.episodes:
            raise ValueError(f"held-out episodes {held_out} must be between 1 and {self.episodes - 1}")
        cut = self.episodes - held_out
        return (ReconData(self.env, self.team_id, [o[:cut] for o in self.obs], self.actions[:cut], self.first,
                          self.execution),
                ReconData(self.env, self.team_id, [o[cut:] for o in self.obs], self.actions[cut:], self.first + cut,
                          self.execution))


def collect(team, episodes: int, first: int = 0, episode_len: int = 25, batch: int = 512,
            progress: Progress | bool | None = None, seeds: SeedRange | str = "reconnaissance/fit",
            execution: str = DEFAULT_EXECUTION) -> ReconData:
    """Clean rollouts of ``team`` under ``execution`` on seeds first .. first + episodes - 1 of the slice
    ``seeds`` (a UsageError naming the slice when they run past it); episodes are reported to ``progress``."""
    if episodes < 1:
        raise ValueError(f"reconnaissance needs at least one episode, got {episodes}")
    block = (seed_range(seeds) if isinstance(seeds, str) else seeds).take(episodes, first)
    cfg = RolloutConfig(episodes=episodes, seed=block.start, episode_len=episode_len, batch=batch, run="recon",
                        execution=execution)
    obs_parts, act_parts = [], []
    bar, own_bar = as_progress(progress, episodes, "reconnaissance", "ep")
    try:
        for b in rollout(team, None, cfg):
            obs_parts.append(b.obs)
            act_parts.append(b.actions)
            bar.update(b.size)
    finally:
        if own_bar:
            bar.close()
    obs = [np.concatenate([p[i] for p in obs_parts]) for i in range(len(obs_parts[0]))]
    index = block.start - seed_range("reconnaissance").start  # ReconData counts in the whole range
    return ReconData(team.env, team.team_id, obs, np.concatenate(act_parts), index, execution)
