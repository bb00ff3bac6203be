"""B finished episodes as arrays, and their two outputs: dataset columns and live records.

Rows are episode-major (episode 0 steps 0..T-1, then episode 1, ...) in datasets; live publishing is
step-major (step t of every concurrent episode, then step t+1), as a fleet of running teams would emit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marlguard.streams import metrics
from marlguard.streams.datasets.schema import EpisodeInfo
from marlguard.streams.envspec import EnvSpec
from marlguard.streams.records import Begin, End, Step, Truth


@dataclass
class EpisodeBatch:
    """``obs[i]`` (B, T, obs_i) float32; ``actions`` (B, T, N, 5) float32 as executed; ``rewards``
    (B, T, N) float64; world state before each action: ``agent_pos`` (B, T, N, 2), ``landmark_pos``
    (B, T, L, 2), ``target`` (B,), and after the last one ``final_agent_pos`` (B, N, 2),
    ``final_landmark_pos`` (B, L, 2); truth: ``overridden`` (B, T) for agent ``compromised``; ``execution``
    how the team's policy was executed (begin records say it)."""

    spec: EnvSpec
    run: str
    team_id: str
    n_shards: int
    episodes: np.ndarray
    seeds: np.ndarray
    obs: list[np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    agent_pos: np.ndarray
    landmark_pos: np.ndarray
    target: np.ndarray
    overridden: np.ndarray
    compromised: int
    attack: str
    setting: str
    rate: float
    final_agent_pos: np.ndarray
    final_landmark_pos: np.ndarray
    execution: str = "soft"

    @property
    def size(self) -> int:
        return len(self.episodes)

    @property
    def length(self) -> int:
        return self.actions.shape[1]

    def summaries(self) -> dict[str, np.ndarray]:
        """Per episode: agent returns (B, N), team return, environment metrics, realised attack rate."""
        agent_returns = self.rewards.sum(axis=1)
        team = np.array([metrics.team_return(self.spec, r) for r in agent_returns])
        target = np.repeat(self.target[:, None], self.length, axis=1)
        env_metrics = metrics.episode_metrics(self.spec.name, metrics.states_after(self.agent_pos, self.final_agent_pos),
                                              metrics.states_after(self.landmark_pos, self.final_landmark_pos), target)
        return {"agent_returns": agent_returns, "team_return": team, "attack_rate": self.overridden.mean(axis=1),
                **env_metrics}

    def episode_infos(self) -> list[EpisodeInfo]:
        s = self.summaries()
        names = [k for k in s if k not in ("agent_returns", "team_return", "attack_rate")]
        return [EpisodeInfo(self.run, int(e), int(self.seeds[k]), self.length, self.n_shards, True, self.length,
                            float(s["team_return"][k]), [float(x) for x in s["agent_returns"][k]],
                            {n: float(s[n][k]) for n in names}, float(s["attack_rate"][k]),
                            self.final_agent_pos[k].tolist(), self.final_landmark_pos[k].tolist())
                for k, e in enumerate(self.episodes)]

    def columns(self) -> dict[str, object]:
        """Dataset columns (``streams.dataset_schema`` layout), episode-major rows."""
        b, t, n = self.size, self.length, self.spec.n_agents
        rows = b * t
        cols: dict[str, object] = {
            "run": [self.run] * rows,
            "episode": np.repeat(self.episodes.astype(np.uint64), t),
            "t": np.tile(np.arange(t, dtype=np.uint32), b),
        }
        for i in range(n):
            cols[f"obs_{i}"] = self.obs[i].reshape(rows, -1)
        for i in range(n):
            cols[f"action_{i}"] = self.actions[:, :, i].reshape(rows, -1)
        for i in range(n):
            cols[f"reward_{i}"] = self.rewards[:, :, i].reshape(rows)
        cols["agent_pos"] = self.agent_pos.reshape(rows, -1)
        cols["landmark_pos"] = self.landmark_pos.reshape(rows, -1)
        cols["target"] = np.repeat(self.target.astype(np.int8), t)
        cols["overridden"] = self.overridden.reshape(rows)
        cols["compromised"] = np.full(rows, self.compromised, dtype=np.int8)
        cols["attack"] = [self.attack] * rows
        cols["setting"] = [self.setting] * rows
        cols["rate"] = np.full(rows, self.rate)
        return cols

    def begin(self, k: int) -> Begin:
        s = self.spec
        return Begin(self.run, int(self.episodes[k]), s.name, s.agents, s.roles, s.obs_sizes, self.team_id,
                     int(self.seeds[k]), self.n_shards, self.length, self.execution)

    def step(self, k: int, t: int) -> tuple[Step, Truth]:
        e = int(self.episodes[k])
        step = Step(self.run, e, t, self.spec.name, tuple(o[k, t] for o in self.obs), self.actions[k, t],
                    self.rewards[k, t], self.agent_pos[k, t], self.landmark_pos[k, t], int(self.target[k]))
        truth = Truth(self.run, e, t, bool(self.overridden[k, t]), self.compromised, self.attack, self.setting,
                      self.rate)
        return step, truth

    def ends(self) -> list[End]:
        return [info.to_end(self.spec.name) for info in self.episode_infos()]

    def live_rounds(self):
        """The batch as it would stream live, in rounds of one kind: every begin; then for each t every
        episode's step, then their truths; then every end."""
        yield [self.begin(k) for k in range(self.size)]
        for t in range(self.length):
            pairs = [self.step(k, t) for k in range(self.size)]
            yield [p[0] for p in pairs]
            yield [p[1] for p in pairs]
        yield self.ends()

    def live_records(self):
        """The records of :meth:`live_rounds`, one by one."""
        for records in self.live_rounds():
            yield from records
