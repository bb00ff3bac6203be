"""The numpy twin as a PettingZoo ``ParallelEnv``: one world of spread or deception, a drop-in for mpe2's.

``parallel_env(env="spread", continuous_actions=c, max_cycles=T)`` behaves as

- ``mpe2.simple_spread_v3.parallel_env(N=3, local_ratio=0.5, max_cycles=T, continuous_actions=c)``, or
- ``mpe2.simple_adversary_v3.parallel_env(N=2, max_cycles=T, continuous_actions=c)`` for ``env="deception"``:

the same agents in the same order, the same observation, action and state spaces, and for the same seed and
actions the same observations, rewards, truncations and states, step for step (tests/test_pettingzoo_env.py).
It is one world (B = 1) of the batched ``Twin``, which stays the fast path for many worlds at once.

- Actions: ``Discrete(5)`` (0 no-op, 1 -x, 2 +x, 3 -y, 4 +y) or ``Box(0, 1, (5,), float32)``, the force being
  u = 5 (a2 - a1, a4 - a3). Continuous actions are executed as float32 vectors clipped to [0, 1], silently.
  mpe2 executes float32 vectors the same way, so the two agree on every action of the space (anything
  ``action_space(agent).sample()`` or a float32 policy gives); a float64 vector is rounded to float32 here,
  whereas mpe2 warns that it lies outside its float32 space and subtracts in float64. Discrete actions
  outside the space are refused (mpe2 asserts).
- Seeding: ``reset(seed=s)`` seeds a generator exactly as mpe2 does (gymnasium's ``seeding.np_random``) and
  draws the start from it in mpe2's order (``mpe.mpe2_reset_world``); ``reset()`` without a seed keeps
  drawing from that generator, as mpe2 does, so a sequence of resets follows mpe2's too.
- Episodes end by truncation only: every agent is truncated after ``max_cycles`` steps and ``agents``
  becomes empty (nothing terminates early in either scenario). ``max_cycles`` is read at each reset.
- ``render_mode=None`` only: the twin draws nothing (use mpe2 itself to watch an episode).

``raw_env`` and ``env`` give the same environment through PettingZoo's AEC API (``parallel_to_aec``), with
the out-of-bounds and order-enforcing wrappers mpe2 applies, following PettingZoo's module conventions.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from marlguard.generator.envs.mpe import mpe2_reset_world
from marlguard.generator.envs.twin import Twin
from marlguard.streams.envspec import ACTION_DIM, env_spec
from marlguard.streams.errors import UsageError

MPE2_NAMES = {"spread": "simple_spread_v3", "deception": "simple_adversary_v3"}
"""The mpe2 environment each twin scenario reproduces."""


def _unbounded_box(size: int) -> spaces.Box:
    """mpe2's observation (and state) space: float32 vectors without bounds."""
    return spaces.Box(low=-np.float32(np.inf), high=+np.float32(np.inf), shape=(size,), dtype=np.float32)


class TwinParallelEnv(ParallelEnv):
    """One twin world of ``env`` ('spread' or 'deception') behind PettingZoo's parallel API.

    ``continuous_actions`` (default False, as mpe2): Box(0, 1, (5,)) vectors instead of Discrete(5) indices.
    ``max_cycles`` (default 25): steps before every agent is truncated. ``render_mode``: None only.
    """

    metadata = {"render_modes": [], "is_parallelizable": True, "name": "marlguard_twin"}

    def __init__(self, env: str = "spread", continuous_actions: bool = False, max_cycles: int = 25,
                 render_mode: str | None = None):
        if render_mode is not None:
            raise UsageError(f"render_mode {render_mode!r}: the twin draws nothing, only None is supported")
        if env not in MPE2_NAMES:
            raise UsageError(f"unknown environment {env!r}; known: {', '.join(MPE2_NAMES)}")
        if max_cycles < 1:
            raise UsageError(f"max_cycles must be at least 1, got {max_cycles}")
        spec = env_spec(env)
        self.env_name = env  # not `env`: PettingZoo wrappers use that name for the env they wrap
        self.continuous_actions = continuous_actions
        self.max_cycles = max_cycles
        self.render_mode = None
        self.metadata = {**self.metadata, "name": f"marlguard_twin_{MPE2_NAMES[env]}"}
        self.possible_agents = list(spec.agents)
        self.agents: list[str] = []
        self.observation_spaces = {a: _unbounded_box(k) for a, k in zip(spec.agents, spec.obs_sizes, strict=True)}
        self.action_spaces = {a: self._make_action_space() for a in spec.agents}
        self.state_space = _unbounded_box(sum(spec.obs_sizes))
        self.np_random, _ = seeding.np_random(None)  # mpe2 starts from an unseeded generator too
        self._twin = Twin(env, n_worlds=1, episode_len=max_cycles, continuous=continuous_actions)
        self._started = False

    def _make_action_space(self) -> spaces.Space:
        if self.continuous_actions:
            return spaces.Box(low=0.0, high=1.0, shape=(ACTION_DIM,), dtype=np.float32)
        return spaces.Discrete(ACTION_DIM)

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    # -- episodes -------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """A new episode; returns (observations, infos). ``options`` is accepted and ignored, as by mpe2."""
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        self._twin.episode_len = self.max_cycles
        obs = self._twin.load(mpe2_reset_world(self.env_name, self.np_random))
        self._started = True
        self.agents = self.possible_agents[:]
        return self._by_agent(obs), {a: {} for a in self.agents}

    def step(self, actions: dict):
        """One step of every live agent; returns (observations, rewards, terminations, truncations, infos).

        ``actions`` needs one action per live agent (others' keys are ignored). After the episode has ended
        it returns five empty dicts, as mpe2 does.
        """
        if not self._started:
            raise UsageError("call reset() before step()")
        if not self.agents:
            return {}, {}, {}, {}, {}
        obs, rewards = self._twin.step(self._action_array(actions))
        agents = self.agents
        truncated = self._twin.done  # after the max_cycles read at reset
        if truncated:
            self.agents = []
        return (self._by_agent(obs), {a: float(rewards[0, i]) for i, a in enumerate(agents)},
                dict.fromkeys(agents, False), dict.fromkeys(agents, truncated), {a: {} for a in agents})

    def _by_agent(self, obs: list[np.ndarray]) -> dict[str, np.ndarray]:
        return {a: o[0] for a, o in zip(self.possible_agents, obs, strict=True)}

    def _action_array(self, actions: dict) -> np.ndarray:
        """The live agents' actions as the twin takes them: ``(1, N, 5)`` float32 or ``(1, N)`` int64."""
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise UsageError(f"no action for {', '.join(missing)}: step() needs one per live agent")
        picked = [actions[a] for a in self.agents]
        if self.continuous_actions:
            try:
                a = np.asarray(picked, dtype=np.float32)
            except (TypeError, ValueError):  # ragged or not numbers
                a = np.full(0, np.nan, dtype=np.float32)
            if a.shape != (len(self.agents), ACTION_DIM) or np.isnan(a).any():
                raise UsageError(f"continuous actions must be {ACTION_DIM}-vectors without NaN, got {picked}")
            return a[None]
        bad = [a for a, k in zip(self.agents, picked, strict=True) if not self.action_spaces[a].contains(k)]
        if bad:
            raise UsageError(f"actions of {', '.join(bad)} are not in Discrete({ACTION_DIM}): {picked}")
        return np.asarray(picked, dtype=np.int64)[None]

    # -- the rest of the API --------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """mpe2's global state: every agent's observation, concatenated in agent order (float32)."""
        if not self._started:
            raise UsageError("call reset() before state()")
        return np.concatenate([o[0] for o in self._twin.observe()])

    def render(self) -> None:
        """Nothing to draw (``render_mode`` is always None); warns as mpe2 does without a render mode."""
        gymnasium.logger.warn("You are calling render method without specifying any render mode.")

    def close(self) -> None:
        """Nothing to release."""


def parallel_env(env: str = "spread", continuous_actions: bool = False, max_cycles: int = 25,
                 render_mode: str | None = None) -> TwinParallelEnv:
    """The twin of ``env`` as a PettingZoo ParallelEnv (mpe2's defaults: discrete actions, 25 cycles)."""
    return TwinParallelEnv(env, continuous_actions=continuous_actions, max_cycles=max_cycles,
                           render_mode=render_mode)


def raw_env(env: str = "spread", continuous_actions: bool = False, max_cycles: int = 25,
            render_mode: str | None = None):
    """The same environment through PettingZoo's AEC API, unwrapped (``parallel_to_aec``'s conversion)."""
    return parallel_to_aec_wrapper(parallel_env(env, continuous_actions, max_cycles, render_mode))


def env(env: str = "spread", continuous_actions: bool = False, max_cycles: int = 25,
        render_mode: str | None = None):
    """The AEC environment with mpe2's wrappers: clip (continuous) or assert (discrete) out-of-bounds
    actions, then enforce the call order."""
    aec = raw_env(env, continuous_actions, max_cycles, render_mode)
    aec = wrappers.ClipOutOfBoundsWrapper(aec) if continuous_actions else wrappers.AssertOutOfBoundsWrapper(aec)
    return wrappers.OrderEnforcingWrapper(aec)
