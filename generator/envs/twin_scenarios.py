"""Observations, rewards and initial states of mpe2's simple_spread and simple_adversary, vectorised.

Each scenario mirrors mpe2's Scenario class for one environment: ``sample`` draws initial states from the
same distribution as ``reset_world``, ``observe`` builds every agent's observation as ``Scenario.observation``
does (computed in float64, returned as float32 like ``SimpleEnv.observe``), and ``rewards`` pays what
``SimpleEnv._execute_world_step`` pays after the physics step. Positions are ``(B, N, 2)``, landmarks
``(B, L, 2)``, targets ``(B,)``.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.envs.twin_physics import ContactPairs
from marlguard.generator.envs.world import NO_TARGET
from marlguard.streams.envspec import env_spec


def _norm(delta: np.ndarray) -> np.ndarray:
    """sqrt(dx^2 + dy^2): mpe2's ``np.sqrt(np.sum(np.square(delta)))``, exactly, over the last axis."""
    dx, dy = delta[..., 0], delta[..., 1]
    return np.sqrt(dx * dx + dy * dy)


def _others(n: int) -> np.ndarray:
    """``others[i]`` = every agent but i, in mpe2's order (``[o for o in world.agents if o is not agent]``)."""
    return np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=np.intp).reshape(n, n - 1)


def _relative(pos: np.ndarray, lm: np.ndarray, others: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Landmarks relative to each agent ``(B, N, L, 2)`` and other agents relative to it ``(B, N, N-1, 2)``.

    Both are ``entity - agent``, the subtraction order mpe2 uses.
    """
    lm_rel = lm[:, None, :, :] - pos[:, :, None, :]
    n = pos.shape[1]
    other_rel = pos[:, others] - pos[:, :, None, :] if n > 1 else pos[:, :, :0]
    return lm_rel, other_rel


class Spread:
    """Cooperative navigation: mpe2 simple_spread_v3, N agents, N landmarks, local_ratio 0.5.

    Observation of agent i: ``[v_i, p_i, (l_k - p_i) for each landmark k, (p_j - p_i) for j != i,
    c_j for j != i]``, the communication c_j always zero (agents are silent) - 18 values for N = 3.

    Reward of agent i, with d(x, y) = |x - y|:
        global  g   = -sum_k min_j d(p_j, l_k)               summed left to right from 0, as mpe2
        local   r_i = -#{j != i : d(p_i, p_j) < 2 * 0.15}    one per overlapping agent (is_collision)
        reward      = g * (1 - 0.5) + r_i * 0.5
    Every agent shares the global distance term and pays only for its own overlaps; both members of an
    overlapping pair pay.
    """

    name = "spread"
    agent_size = 0.15  # Scenario.make_world sets agent.size = 0.15; agents collide, landmarks do not
    local_ratio = 0.5

    def __init__(self, n: int = 3):
        self.n_agents = n
        self.n_landmarks = n
        self.collide = True
        self.obs_sizes = (4 + 2 * n + 4 * (n - 1),) * n
        self.others = _others(n)

    def sample(self, rng: np.random.Generator, b: int):
        """(pos, vel, landmarks, target): positions U(-1, 1)^2 each, velocities zero, no target."""
        pos = rng.uniform(-1.0, 1.0, (b, self.n_agents, 2))
        lm = rng.uniform(-1.0, 1.0, (b, self.n_landmarks, 2))
        return pos, np.zeros_like(pos), lm, np.full(b, NO_TARGET, dtype=np.int64)

    def observe(self, pos, vel, lm, target) -> list[np.ndarray]:
        b, n = pos.shape[:2]
        lm_rel, other_rel = _relative(pos, lm, self.others)
        out = np.zeros((b, n, self.obs_sizes[0]), dtype=np.float32)  # the tail stays zero: comm
        out[..., 0:2] = vel  # float64 -> float32 on assignment rounds as mpe2's .astype(np.float32)
        out[..., 2:4] = pos
        e = 4 + 2 * self.n_landmarks
        out[..., 4:e] = lm_rel.reshape(b, n, -1)
        out[..., e:e + 2 * (n - 1)] = other_rel.reshape(b, n, -1)
        return [out[:, i] for i in range(n)]

    def rewards(self, pos, lm, target, pairs: ContactPairs) -> np.ndarray:
        dist = _norm(pos[:, :, None, :] - lm[:, None, :, :])  # (B, N, L): agent - landmark, as mpe2
        nearest = dist.min(axis=1)
        g = -nearest[:, 0]  # mpe2: rew = 0; rew -= min(...) per landmark, in landmark order
        for k in range(1, self.n_landmarks):
            g = g - nearest[:, k]
        local = -pairs.collision_counts(pos)
        return g[:, None] * (1 - self.local_ratio) + local * self.local_ratio


class Deception:
    """Physical deception: mpe2 simple_adversary_v3, N = 2 good agents, 1 adversary (agent 0), N landmarks.

    Nothing collides (agent.collide = landmark.collide = False), so the physics is damping and control only.
    Observations: adversary ``[(l_k - p_0) for each k, (p_j - p_0) for j != 0]`` (8 values); good agent i
    ``[t - p_i, (l_k - p_i) for each k, (p_j - p_i) for j != i]`` (10 values), t the target landmark.

    Rewards, d(x, y) = |x - y|:
        adversary     r_0 = -d(p_0, t)
        good agents   r_i = -min_{j good} d(p_j, t) + d(p_0, t)    the same for every good agent
    """

    name = "deception"
    agent_size = 0.15

    def __init__(self, n_good: int = 2):
        self.n_agents = n_good + 1
        self.n_landmarks = n_good
        self.collide = False
        self.obs_sizes = (4 * n_good,) + (2 + 4 * n_good,) * n_good
        self.others = _others(self.n_agents)

    def sample(self, rng: np.random.Generator, b: int):
        """(pos, vel, landmarks, target): target uniform over landmarks, positions U(-1, 1)^2 each."""
        target = rng.integers(self.n_landmarks, size=b).astype(np.int64)
        pos = rng.uniform(-1.0, 1.0, (b, self.n_agents, 2))
        lm = rng.uniform(-1.0, 1.0, (b, self.n_landmarks, 2))
        return pos, np.zeros_like(pos), lm, target

    @staticmethod
    def _goal(lm, target) -> np.ndarray:
        return lm[np.arange(lm.shape[0]), target]  # (B, 2)

    def observe(self, pos, vel, lm, target) -> list[np.ndarray]:
        b, n = pos.shape[:2]
        lm_rel, other_rel = _relative(pos, lm, self.others)
        adv = np.concatenate([lm_rel[:, 0].reshape(b, -1), other_rel[:, 0].reshape(b, -1)], axis=1)
        goal_rel = self._goal(lm, target)[:, None, :] - pos[:, 1:]
        good = np.concatenate([goal_rel, lm_rel[:, 1:].reshape(b, n - 1, -1),
                               other_rel[:, 1:].reshape(b, n - 1, -1)], axis=2).astype(np.float32)
        return [adv.astype(np.float32)] + [good[:, i] for i in range(n - 1)]

    def rewards(self, pos, lm, target, pairs: ContactPairs) -> np.ndarray:
        d = _norm(pos - self._goal(lm, target)[:, None, :])  # (B, N): a.p_pos - a.goal_a.p_pos
        out = np.empty_like(d)
        out[:, 0] = -d[:, 0]
        # agent_reward: pos_rew = -min(good distances); adv_rew = sum over adversaries (0 + d_0 = d_0)
        out[:, 1:] = (-d[:, 1:].min(axis=1) + d[:, 0])[:, None]
        return out


SCENARIOS = {"spread": Spread, "deception": Deception}


def make_scenario(env: str):
    """The scenario for ``env`` ('spread' or 'deception'), checked against the streams contract."""
    spec = env_spec(env)
    scenario = SCENARIOS[env]()
    assert scenario.obs_sizes == spec.obs_sizes and scenario.n_landmarks == spec.n_landmarks
    return scenario
