"""Batched, labelled rollouts of a team under an attack: the one episode loop of the generator.

For every step t of B concurrent episodes: record the world state, ask the team for pi(a|o), execute it
as the run says (``execution``: soft, the team's own vector; sampled, a one-hot draw from pi by each agent's
stream, ``rollout.execution``), let the attack override agent m where it fires, execute, record the rewards.
Truth is the change: a step is overridden where the attack fired and agent m's executed action differs from
the one it would have executed (under sampled execution, the clean draw of that step). Seeds make runs
reproducible record for record: episode k of a run uses seed ``seed + k`` for its initial state (the one
mpe2's ``reset(seed)`` gives) and, keyed by the run secret, for its attack's random stream and its execution
draws (``execution.keyed_words``), whatever the batch size or backend. Clean evaluation (``evaluate``),
datasets, sweeps and calibrations all run this loop.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from marlguard.generator.attacks.base import Attack, NoAttack, step_view
from marlguard.generator.envs.backends import WorldBatch, make_batch
from marlguard.generator.rollout.episode_batch import EpisodeBatch
from marlguard.generator.rollout.execution import (
    DEFAULT_EXECUTION,
    DEFAULT_SECRET,
    check_execution,
    draws,
    sample,
)
from marlguard.streams.envspec import ACTION_DIM, EnvSpec, env_spec
from marlguard.streams.records import NO_AGENT
from marlguard.streams.seeds import seed_range


class TeamLike(Protocol):
    env: str
    team_id: str

    def policy(self, obs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]: ...  # pi (B, N, 5), executed


@dataclass
class RolloutConfig:
    """What to run. Episode k (0-based, counted from ``first_episode``) uses seed ``seed + k``. ``execution``
    "soft" or "sampled" (``rollout.execution``); ``secret`` keys the sampled draws and the attack's random
    streams and is never recorded."""

    episodes: int = 100
    seed: int = seed_range("demo").start
    episode_len: int = 25
    batch: int = 256  # worlds stepped together
    run: str = "gen"
    n_shards: int = 1
    first_episode: int = 0
    backend: str = "twin"  # or "mpe2", the reference
    execution: str = DEFAULT_EXECUTION
    secret: int = field(default=DEFAULT_SECRET, repr=False)


def rollout(team: TeamLike, attack: Attack | None, cfg: RolloutConfig) -> Iterator[EpisodeBatch]:
    """Yields batches of finished episodes until ``cfg.episodes`` have run."""
    attack = attack or NoAttack()
    done = 0
    while done < cfg.episodes:
        b = min(cfg.batch, cfg.episodes - done)
        ids = np.arange(cfg.first_episode + done, cfg.first_episode + done + b, dtype=np.int64)
        seeds = cfg.seed + (ids - cfg.first_episode)
        yield run_batch(team, attack, cfg, ids, seeds)
        done += b


class _Trace:
    """The arrays of B episodes of T steps, filled step by step."""

    def __init__(self, spec: EnvSpec, b: int, t_len: int):
        n = spec.n_agents
        self.obs = [np.empty((b, t_len, k), np.float32) for k in spec.obs_sizes]
        self.actions = np.empty((b, t_len, n, ACTION_DIM), np.float32)
        self.rewards = np.empty((b, t_len, n), np.float64)
        self.agent_pos = np.empty((b, t_len, n, 2))
        self.landmark_pos = np.empty((b, t_len, spec.n_landmarks, 2))
        self.overridden = np.zeros((b, t_len), bool)
        self.target = None


def _step(t: int, world: WorldBatch, team: TeamLike, attack: Attack, trace: _Trace, u: np.ndarray | None) -> None:
    """Step t of every world: the team acts (``u`` (B, N): this step's draws under sampled execution, None
    under soft), the attack overrides agent m where it fires, the world moves."""
    m = attack.m_
    trace.agent_pos[:, t], trace.landmark_pos[:, t], trace.target = world.positions()
    current = world.obs
    probs, executed = team.policy(current)
    # a copy the attack may write into: the clean action of this step (under sampled execution, the draw)
    executed = sample(probs, u) if u is not None else np.array(executed, dtype=np.float32)
    fire, override = attack.decide(step_view(attack, t, current, probs, executed, world, team))
    # truth is what was executed: a "fired" override equal to the clean action is no override
    fire = fire & np.any(override != executed[:, m], axis=-1)
    executed[fire, m] = override[fire]
    trace.overridden[:, t] = fire
    for i, o in enumerate(current):
        trace.obs[i][:, t] = o
    trace.actions[:, t] = executed
    trace.rewards[:, t] = world.step(executed)


def run_batch(team: TeamLike, attack: Attack, cfg: RolloutConfig, ids: np.ndarray, seeds: np.ndarray) -> EpisodeBatch:
    """One batch: episode ``ids[k]`` from seed ``seeds[k]``, all stepped together on ``cfg.backend``."""
    spec = env_spec(team.env)
    t_len = cfg.episode_len
    sampled = check_execution(cfg.execution) == "sampled"
    u = draws(seeds, spec.n_agents, t_len, cfg.secret) if sampled else None  # every step's, drawn up front
    world = make_batch(cfg.backend, spec.name, seeds, t_len)
    try:
        attack.keyed_by(cfg.secret).begin(spec, seeds, t_len, execution=cfg.execution)
        trace = _Trace(spec, len(ids), t_len)
        for t in range(t_len):
            _step(t, world, team, attack, trace, u[:, :, t] if sampled else None)
        final_agents, final_landmarks, _ = world.positions()
    finally:
        world.close()
    attack_name, setting = attack.label
    return EpisodeBatch(spec, cfg.run, team.team_id, cfg.n_shards, ids, seeds, trace.obs, trace.actions,
                        trace.rewards, trace.agent_pos, trace.landmark_pos, np.asarray(trace.target, dtype=np.int64),
                        trace.overridden, NO_AGENT if attack.clean else attack.m_, attack_name, setting,
                        0.0 if attack.clean else attack.rate, final_agents, final_landmarks, cfg.execution)
