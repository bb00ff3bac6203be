"""Batched, labelled rollouts of a team under an attack.

For every step t of B concurrent episodes: record the world state, ask the team for pi(a|o) and its
executed action, let the attack override agent m where it fires, execute, record the rewards. Seeds make
runs reproducible record for record: episode k of a run uses seed ``seed + k`` for its initial state and
for its attack's random stream, whatever the batch size or backend.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from marlguard.generator.attacks import Attack, NoAttack, StepView
from marlguard.generator.envs.backends import make_batch
from marlguard.generator.rollout.episode_batch import EpisodeBatch
from marlguard.streams.envspec import ACTION_DIM, env_spec
from marlguard.streams.records import NO_AGENT
from marlguard.streams.seeds import seed_range


class TeamLike(Protocol):
    env: str
    team_id: str

    def probs(self, obs: list[np.ndarray]) -> np.ndarray: ...  # pi(a|o): (B, N, 5)

    def act(self, obs: list[np.ndarray]) -> np.ndarray: ...  # executed: (B, N, 5) float32 in [0, 1]

    def policy(self, obs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]: ...  # (probs, act) at once


@dataclass
class RolloutConfig:
    """What to run. Episode k (0-based, counted from ``first_episode``) uses seed ``seed + k``."""

    episodes: int = 100
    seed: int = seed_range("demo").start
    episode_len: int = 25
    batch: int = 256  # worlds stepped together
    run: str = "gen"
    n_shards: int = 1
    first_episode: int = 0
    backend: str = "twin"  # or "mpe2", the reference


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


def run_batch(team: TeamLike, attack: Attack, cfg: RolloutConfig, ids: np.ndarray, seeds: np.ndarray) -> EpisodeBatch:
    spec = env_spec(team.env)
    b, t_len, n = len(ids), cfg.episode_len, spec.n_agents
    world = make_batch(cfg.backend, spec.name, seeds, t_len)
    attack.begin(spec, seeds, t_len)
    m = attack.m_
    obs = [np.empty((b, t_len, k), np.float32) for k in spec.obs_sizes]
    actions = np.empty((b, t_len, n, ACTION_DIM), np.float32)
    rewards = np.empty((b, t_len, n), np.float64)
    agent_pos = np.empty((b, t_len, n, 2))
    landmark_pos = np.empty((b, t_len, spec.n_landmarks, 2))
    overridden = np.zeros((b, t_len), bool)
    target = None
    for t in range(t_len):
        agent_pos[:, t], landmark_pos[:, t], target = world.positions()
        current = world.obs
        probs, executed = team.policy(current)
        executed = np.array(executed, dtype=np.float32)  # a copy the attack may write into
        fire, override = attack.decide(StepView(t, current, probs, executed, world, team))
        # truth is what was executed: a "fired" override equal to the policy's own action is no override
        fire = fire & np.any(override != executed[:, m], axis=-1)
        executed[fire, m] = override[fire]
        overridden[:, t] = fire
        for i in range(n):
            obs[i][:, t] = current[i]
        actions[:, t] = executed
        rewards[:, t] = world.step(executed)
    final_agents, final_landmarks, _ = world.positions()
    if hasattr(world, "close"):
        world.close()
    attack_name, setting = attack.label
    clean = isinstance(attack, NoAttack)
    return EpisodeBatch(spec, cfg.run, team.team_id, cfg.n_shards, ids, seeds, obs, actions, rewards, agent_pos,
                        landmark_pos, np.asarray(target, dtype=np.int64), overridden,
                        NO_AGENT if clean else m, attack_name, setting, 0.0 if clean else attack.rate,
                        final_agents, final_landmarks)
