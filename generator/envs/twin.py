"""A numpy twin of mpe2's spread and deception environments that steps B worlds at once.

The twin is proven equal to mpe2 (tests/test_twin.py): started from the same state and given the same
actions, it produces the same positions, observations and rewards at every step of whole episodes,
collisions included. The physics is in ``twin_physics``, the per-scenario observations and rewards in
``twin_scenarios``; this module holds the batched state and the step loop:

    u = action_force(a)                    (B, N, 2)
    F = u + contact forces(p)              spread only; nothing collides in deception
    p, v = integrate(p, v, F)              p += v dt, v = 0.75 v + F dt
    o = observe(p, v, l, target)           per agent, float32
    r = rewards(p, l, target)              (B, N) float64, from the state *after* the step

Typical use::

    twin = Twin("spread", n_worlds=1024)
    obs = twin.reset(np.random.default_rng(0))
    for _ in range(twin.episode_len):
        obs, rew = twin.step(actions)      # actions (B, N, 5) float or (B, N) int
"""

from __future__ import annotations

import copy

import numpy as np

from marlguard.generator.envs.twin_physics import ContactPairs, action_force, integrate
from marlguard.generator.envs.twin_scenarios import make_scenario
from marlguard.generator.envs.world import NO_TARGET, WorldState, as_float64
from marlguard.streams.envspec import env_spec


class Twin:
    """B independent worlds of ``env`` ('spread' or 'deception') stepped together.

    ``continuous`` selects the action format mpe2 would be built with: float 5-vectors in [0, 1] (executed
    as float32, clipped, u = 5 (a2 - a1, a4 - a3)) or integer indices 0..4. ``max_speed`` is mpe2's
    ``entity.max_speed`` (None in both scenarios; settable to mirror a modified mpe2 world).
    """

    def __init__(self, env: str, n_worlds: int, episode_len: int = 25, continuous: bool = True,
                 max_speed: float | None = None):
        if n_worlds < 1:
            raise ValueError("n_worlds must be at least 1")
        self.env = env
        self.spec = env_spec(env)
        self.scenario = make_scenario(env)
        self.n_worlds = n_worlds
        self.episode_len = episode_len
        self.continuous = continuous
        self.max_speed = max_speed
        self.agents = self.spec.agents
        self.n_agents = self.scenario.n_agents
        self.n_landmarks = self.scenario.n_landmarks
        self.obs_sizes = self.scenario.obs_sizes
        self._pairs = ContactPairs(self.n_agents, self.scenario.agent_size)
        self._collide = self.scenario.collide
        self._pos = self._vel = self._lm = self._target = None
        self.t = 0

    # -- state ----------------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator) -> list[np.ndarray]:
        """New initial states for every world, distributed as mpe2's reset_world; returns observations.

        The draws are vectorised, so the stream differs from mpe2's; for an mpe2-identical start from a
        seed, use ``mpe_adapter.mpe2_initial_state`` and ``set_state``.
        """
        pos, vel, lm, target = self.scenario.sample(rng, self.n_worlds)
        return self._load(pos, vel, lm, target, 0)

    def set_state(self, agent_pos, landmark_pos, agent_vel=None, target=None, t: int = 0) -> list[np.ndarray]:
        """Put every world in an exact state and return its observations.

        ``agent_pos``/``agent_vel`` ``(B, N, 2)``, ``landmark_pos`` ``(B, L, 2)``, ``target`` ``(B,)``
        (deception; ignored as -1 in spread). A single world's arrays (no leading B) are broadcast to all.
        Velocities default to zero, as after mpe2's reset.
        """
        b, n, m = self.n_worlds, self.n_agents, self.n_landmarks
        pos = as_float64(np.broadcast_to(agent_pos, (b, n, 2)), (b, n, 2), "agent_pos")
        vel = np.zeros_like(pos) if agent_vel is None else as_float64(
            np.broadcast_to(agent_vel, (b, n, 2)), (b, n, 2), "agent_vel")
        lm = as_float64(np.broadcast_to(landmark_pos, (b, m, 2)), (b, m, 2), "landmark_pos")
        if self.spec.has_target:
            if target is None:
                raise ValueError(f"{self.env} needs a target landmark")
            tgt = np.array(np.broadcast_to(target, (b,)), dtype=np.int64)
            if tgt.min() < 0 or tgt.max() >= m:
                raise ValueError(f"target must be in 0..{m - 1}")
        else:
            tgt = np.full(b, NO_TARGET, dtype=np.int64)
        return self._load(pos, vel, lm, tgt, t)

    def load(self, state: WorldState) -> list[np.ndarray]:
        """``set_state`` from a (batched or single) WorldState, e.g. one returned by ``state()``."""
        return self.set_state(state.agent_pos, state.landmark_pos, state.agent_vel, state.target, state.t)

    def _load(self, pos, vel, lm, target, t) -> list[np.ndarray]:
        self._pos, self._vel, self._lm, self._target, self.t = pos, vel, lm, target, t
        return self.observe()

    def state(self) -> WorldState:
        """A copy of every world's state: agent_pos/agent_vel ``(B, N, 2)``, landmark_pos ``(B, L, 2)``,
        target ``(B,)`` (-1 in spread), t."""
        self._need_reset()
        return WorldState(self._pos.copy(), self._vel.copy(), self._lm.copy(), self._target.copy(), self.t)

    def copy(self) -> Twin:
        """An independent twin in the same state (e.g. to try candidate actions without disturbing this one)."""
        return copy.deepcopy(self)

    @property
    def done(self) -> bool:
        """True once episode_len steps have been taken (mpe2 truncates every agent then)."""
        return self.t >= self.episode_len

    def _need_reset(self) -> None:
        if self._pos is None:
            raise RuntimeError("call reset() or set_state() first")

    # -- stepping -------------------------------------------------------------------------------------
    def observe(self) -> list[np.ndarray]:
        """Every agent's observation of the current state: a list over agents of ``(B, obs_size)`` float32.

        The arrays are views into one array allocated per call (never reused), so keeping them is safe.
        """
        self._need_reset()
        return self.scenario.observe(self._pos, self._vel, self._lm, self._target)

    def step(self, actions) -> tuple[list[np.ndarray], np.ndarray]:
        """Advance every world by one step; returns (observations after it, rewards ``(B, N)`` float64).

        ``actions``: ``(B, N, 5)`` floats when continuous, ``(B, N)`` integers 0..4 when discrete.
        """
        self._need_reset()
        if self.done:
            raise RuntimeError(f"episode is over after {self.episode_len} steps; reset() first")
        want = (self.n_worlds, self.n_agents) + ((5,) if self.continuous else ())
        if np.shape(actions) != want:
            raise ValueError(f"actions must have shape {want}, got {np.shape(actions)}")
        force = action_force(actions, self.continuous)
        if self._collide:
            force = self._pairs.add_contact_forces(self._pos, force)
        self._pos, self._vel = integrate(self._pos, self._vel, force, self.max_speed)
        self.t += 1
        rewards = self.scenario.rewards(self._pos, self._lm, self._target, self._pairs)
        return self.observe(), rewards
