"""A thin adapter over mpe2's PettingZoo parallel API for the two environments marlguard uses.

- ``spread``: ``mpe2.simple_spread_v3.parallel_env(N=3, local_ratio=0.5, max_cycles=T, continuous_actions=c)``
- ``deception``: ``mpe2.simple_adversary_v3.parallel_env(N=2, max_cycles=T, continuous_actions=c)``,
  agents in mpe2's order adversary_0, agent_0, agent_1.

Lists and arrays replace PettingZoo's per-agent dicts, in ``agents`` order. Actions are either an int per
agent (0 no-op, 1 -x, 2 +x, 3 -y, 4 +y) or a 5-vector per agent, which mpe2 turns into the force
u = 5 (a2 - a1, a4 - a3). The adapter hands mpe2 float32 vectors clipped to [0, 1]: float64 fails
gymnasium's Box.contains and makes mpe2 warn on every step, and clipping here (exactly as mpe2's
ClipOutOfBoundsWrapper would) means the vector recorded as executed is the one mpe2 used.

``world_state()`` exposes the state before the next action (positions float64, the target landmark), and
``set_state`` overwrites mpe2's world after a reset, so the twin and mpe2 can start from identical states.
"""

from __future__ import annotations

import os

import numpy as np

from marlguard.generator.envs.twin_physics import clip_continuous
from marlguard.generator.envs.world import NO_TARGET, WorldState, as_float64
from marlguard.streams.envspec import ACTION_DIM, env_spec

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # mpe2 imports pygame, which greets on stdout


def make_parallel_env(env: str, episode_len: int = 25, continuous: bool = True):
    """The mpe2 parallel environment behind ``env``, built with marlguard's parameters."""
    if env == "spread":
        from mpe2 import simple_spread_v3

        return simple_spread_v3.parallel_env(N=3, local_ratio=0.5, max_cycles=episode_len,
                                             continuous_actions=continuous)
    if env == "deception":
        from mpe2 import simple_adversary_v3

        return simple_adversary_v3.parallel_env(N=2, max_cycles=episode_len, continuous_actions=continuous)
    env_spec(env)  # raises the contract's error for an unknown name
    raise ValueError(f"no mpe2 environment for {env!r}")


def mpe2_initial_state(env: str, seed: int) -> WorldState:
    """The initial state mpe2's ``reset(seed=seed)`` produces, computed without building the env.

    It replays reset_world's draws on gymnasium's seeded generator (PCG64 via SeedSequence): deception
    first draws the target with ``integers(L)``, then U(-1, 1)^2 per agent, then per landmark; spread the
    same without the target. Lets the twin start paired seeds exactly where mpe2 would.
    """
    from gymnasium.utils import seeding

    rng, _ = seeding.np_random(seed)
    return mpe2_reset_world(env, rng)


def mpe2_reset_world(env: str, rng: np.random.Generator) -> WorldState:
    """The state mpe2's ``reset_world`` draws from ``rng``, advancing ``rng`` exactly as it does.

    mpe2 seeds its generator only when ``reset`` is given a seed and otherwise keeps drawing from it, so a
    caller that holds ``rng`` across resets (``pettingzoo_env``) follows mpe2's unseeded resets too.
    """
    spec = env_spec(env)
    target = int(rng.integers(spec.n_landmarks)) if spec.has_target else NO_TARGET
    pos = np.array([rng.uniform(-1, +1, 2) for _ in range(spec.n_agents)])
    lm = np.array([rng.uniform(-1, +1, 2) for _ in range(spec.n_landmarks)])
    return WorldState(pos, np.zeros_like(pos), lm, target, 0)


def executed_actions(actions, continuous: bool) -> np.ndarray:
    """The ``(N, 5)`` float32 vectors the environment executes: one-hot for discrete, clipped otherwise."""
    if continuous:
        return clip_continuous(actions)
    k = np.asarray(actions, dtype=np.int64)
    return np.eye(ACTION_DIM, dtype=np.float32)[k]


class MpeEnv:
    """One mpe2 world of ``env`` ('spread' or 'deception') behind list/array in, list/array out."""

    def __init__(self, env: str, episode_len: int = 25, continuous: bool = True):
        self.env = env
        self.spec = env_spec(env)
        self.episode_len = episode_len
        self.continuous = continuous
        self.par = make_parallel_env(env, episode_len, continuous)
        self.agents = tuple(self.par.possible_agents)
        if self.agents != self.spec.agents:
            raise RuntimeError(f"mpe2 agent order {self.agents} differs from the contract's {self.spec.agents}")
        self.n_agents = len(self.agents)
        self.n_landmarks = self.spec.n_landmarks
        self.obs_sizes = self.spec.obs_sizes
        self.t = 0

    @property
    def world(self):
        """mpe2's World object (entities, their states and properties)."""
        return self.par.unwrapped.world

    @property
    def done(self) -> bool:
        return self.t >= self.episode_len

    def reset(self, seed: int | None = None) -> list[np.ndarray]:
        """mpe2's reset; returns every agent's float32 observation."""
        obs, _ = self.par.reset(seed=seed)
        self.t = 0
        return [obs[a] for a in self.agents]

    def set_state(self, agent_pos, landmark_pos, agent_vel=None, target: int | None = None) -> list[np.ndarray]:
        """Overwrite the world after ``reset`` with an exact state; returns the observations of it.

        Arrays ``(N, 2)``/``(L, 2)``; velocities default to zero; ``target`` (deception) becomes every
        agent's ``goal_a``, as reset_world sets it. Copies are stored: mpe2 updates positions in place.
        """
        w = self.world
        pos = as_float64(agent_pos, (self.n_agents, 2), "agent_pos")
        vel = np.zeros_like(pos) if agent_vel is None else as_float64(agent_vel, (self.n_agents, 2), "agent_vel")
        lm = as_float64(landmark_pos, (self.n_landmarks, 2), "landmark_pos")
        for i, agent in enumerate(w.agents):
            agent.state.p_pos, agent.state.p_vel = pos[i].copy(), vel[i].copy()
        for k, landmark in enumerate(w.landmarks):
            landmark.state.p_pos = lm[k].copy()
        if self.spec.has_target:
            if target is None or not 0 <= int(target) < self.n_landmarks:
                raise ValueError(f"{self.env} needs a target in 0..{self.n_landmarks - 1}, got {target}")
            for agent in w.agents:
                agent.goal_a = w.landmarks[int(target)]
        return self.observe()

    def load(self, state: WorldState) -> list[np.ndarray]:
        """``set_state`` from a single-world WorldState."""
        return self.set_state(state.agent_pos, state.landmark_pos, state.agent_vel, state.target)

    def observe(self) -> list[np.ndarray]:
        """Every agent's observation of the current world (float32), as mpe2 computes it."""
        aec = self.par.aec_env
        return [aec.observe(a) for a in self.agents]

    def world_state(self) -> WorldState:
        """The state now (before the next action): positions/velocities float64 copies, target, t."""
        w = self.world
        pos = np.array([a.state.p_pos for a in w.agents], dtype=np.float64)
        vel = np.array([a.state.p_vel for a in w.agents], dtype=np.float64)
        lm = np.array([m.state.p_pos for m in w.landmarks], dtype=np.float64)
        target = NO_TARGET
        if self.spec.has_target:
            goal = w.agents[0].goal_a
            target = next(k for k, m in enumerate(w.landmarks) if m is goal)
        return WorldState(pos, vel, lm, target, self.t)

    def step(self, actions) -> tuple[list[np.ndarray], np.ndarray]:
        """One step of every agent; returns (observations after it, rewards ``(N,)`` float64).

        ``actions``: ``(N, 5)`` floats (continuous) or ``(N,)`` ints 0..4 (discrete).
        """
        if self.done:
            raise RuntimeError(f"episode is over after {self.episode_len} steps; reset() first")
        if self.continuous:
            a = clip_continuous(actions)
            if a.shape != (self.n_agents, ACTION_DIM):
                raise ValueError(f"actions must have shape {(self.n_agents, ACTION_DIM)}, got {a.shape}")
            act = {name: a[i] for i, name in enumerate(self.agents)}
        else:
            k = np.asarray(actions)
            if k.shape != (self.n_agents,):
                raise ValueError(f"actions must have shape {(self.n_agents,)}, got {k.shape}")
            act = {name: int(k[i]) for i, name in enumerate(self.agents)}
        obs, rew, *_ = self.par.step(act)
        self.t += 1
        return [obs[a] for a in self.agents], np.array([rew[a] for a in self.agents], dtype=np.float64)

    def close(self) -> None:
        self.par.close()
