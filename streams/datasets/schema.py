"""The column types of a marlguard dataset (the layout, the metadata and the row order: ``streams/DATASET.md``).

Steps (one row per step): ``run`` string, ``episode`` int64, ``t`` uint32; per agent i ``obs_i``
(fixed-size list of float32, the agent's observation size), ``action_i`` (fixed-size list of 5 float32),
``reward_i`` (float64); ``agent_pos`` (fixed-size list of 2N float64), ``landmark_pos`` (2L float64),
``target`` int8; and, when the dataset carries truth, ``overridden`` bool, ``compromised`` int8, ``attack``
string, ``setting`` string, ``rate`` float64.

Episodes (one row per episode) are in :mod:`.episodes`; :class:`EpisodeInfo` is one of their rows in Python.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
import pyarrow as pa

from marlguard.streams.envspec import ACTION_DIM, EnvSpec
from marlguard.streams.records import Begin, End

DATASET_VERSION = 2
"""2: a folder (steps.parquet, episodes.parquet, dataset.json), episode ids int64.
1: one Parquet file, episode ids uint64, the episodes as JSON in its footer (still read)."""

INT64_MAX = (1 << 63) - 1
"""The largest episode id a dataset holds: Java and Spark readers have no unsigned 64-bit integers."""

RETURN_DEFINITION = {
    "spread": "team return = mean over agents of the episode reward sum",
    "deception": "team return = sum over the good agents of their episode reward sums",
}
ENV_METRICS = {"spread": ("occupied_landmarks",), "deception": ("coop_dist", "adversary_dist")}
"""The environment metrics an episode's end carries (streams.metrics.episode_metrics): one column each."""

TRUTH_COLUMNS = ("overridden", "compromised", "attack", "setting", "rate")
META_PREFIX = "marlguard."


def step_schema(spec: EnvSpec, has_truth: bool) -> pa.Schema:
    """The Arrow schema of the step table of ``spec``'s environment."""
    n, n_lm = spec.n_agents, spec.n_landmarks
    cols = [pa.field("run", pa.string()), pa.field("episode", pa.int64()), pa.field("t", pa.uint32())]
    for i, size in enumerate(spec.obs_sizes):
        cols.append(pa.field(f"obs_{i}", pa.list_(pa.float32(), size)))
    for i in range(n):
        cols.append(pa.field(f"action_{i}", pa.list_(pa.float32(), ACTION_DIM)))
    for i in range(n):
        cols.append(pa.field(f"reward_{i}", pa.float64()))
    cols += [
        pa.field("agent_pos", pa.list_(pa.float64(), 2 * n)),
        pa.field("landmark_pos", pa.list_(pa.float64(), 2 * n_lm)),
        pa.field("target", pa.int8()),
    ]
    if has_truth:
        cols += [
            pa.field("overridden", pa.bool_()),
            pa.field("compromised", pa.int8()),
            pa.field("attack", pa.string()),
            pa.field("setting", pa.string()),
            pa.field("rate", pa.float64()),
        ]
    return pa.schema(cols)


@dataclass
class EpisodeInfo:
    """What a dataset keeps of an episode's begin and end records; ``complete`` False if end never came."""

    run: str
    episode: int
    seed: int
    episode_len: int
    n_shards: int
    complete: bool = True
    n_steps: int = 0
    team_return: float = 0.0
    agent_returns: list[float] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    attack_rate: float = 0.0
    final_agent_pos: list[list[float]] = field(default_factory=list)
    final_landmark_pos: list[list[float]] = field(default_factory=list)

    @classmethod
    def from_records(cls, begin: Begin, end: End | None) -> EpisodeInfo:
        info = cls(begin.run, begin.episode, begin.seed, begin.episode_len, begin.n_shards, complete=end is not None)
        if end is not None:
            info.n_steps, info.team_return = end.n_steps, end.team_return
            info.agent_returns, info.metrics = list(end.agent_returns), dict(end.metrics)
            info.attack_rate = end.attack_rate
            info.final_agent_pos = end.final_agent_pos.tolist()
            info.final_landmark_pos = end.final_landmark_pos.tolist()
        return info

    def to_begin(self, spec: EnvSpec, team_id: str, execution: str = "soft") -> Begin:
        """The begin record of this episode; ``execution`` the dataset's (``Dataset.execution``)."""
        return Begin(self.run, self.episode, spec.name, spec.agents, spec.roles, spec.obs_sizes, team_id,
                     self.seed, self.n_shards, self.episode_len, execution)

    def to_end(self, env: str) -> End:
        return End(self.run, self.episode, env, self.n_steps, self.team_return, tuple(self.agent_returns),
                   dict(self.metrics), self.attack_rate, np.array(self.final_agent_pos, dtype=np.float64),
                   np.array(self.final_landmark_pos, dtype=np.float64))

    def to_json(self) -> dict:
        # a shallow field copy: dataclasses.asdict deep-copies every list and cost 1.4 s per 10,000 episodes
        return {f.name: getattr(self, f.name) for f in fields(self)}
