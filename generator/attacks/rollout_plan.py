"""Rollout planning (Bertsekas' rollout / one step of policy improvement) over the five primitives of agent m.

For B worlds in state s_t (the team's joint action a_t about to run, the other agents' draws of step t
already made) and each primitive c of agent m, K continuations of the rest of the episode are simulated on
copies of the true state (the numpy twin, proven equal to mpe2):

    s^{c,k}_{t+1}   = step(s_t, a_t with a_t^m <- e_c)
    a^{c,k}_{s,j}   = e_K,  K ~ pi_j(.|o_j(s^{c,k}_s)) by the uniform u^k_{s,j}    every agent j != m, s > t
    a^{c,k}_{s,m}   = base(s^{c,k}_s)                                              agent m's base policy
    Q(c)            = (1/K) sum_k sum_{s=t..T-1} R_team(s^{c,k}_{s+1})

with common random numbers: the uniforms u^k (one per continuation k, step s, agent j) are the same for
every branch c, so Q(c) - Q(c') carries no noise of the teammates' draws that does not depend on c. The
planner plays argmin_c Q(c) (a tie goes to the base policy's own choice at t, so with exact Q the rollout
rule is never worse than its base: the rollout theorem). R_team is the team return's per-step reward
(deception: the sum over the good agents; spread: the mean over agents, ``streams.metrics.team_return``).

Base policies of agent m (``BASES``): "adversarial" the first choice of the shipped white adversarial policy's
ranking; "least" argmin pi_m (the least-preferred rule); "repeat" the branch's primitive held to the end;
"clean" m's own policy (a draw from pi_m). With ``rate`` < 1 the base plays its rule with probability
``rate`` per step and m's own draw otherwise (the continuation of the attack at that rate).

Depth 2 (``PlanConfig.depth``) searches 5 x 6 open-loop plans, a primitive c at t and at t + 1 a primitive
c' or the base rule (b), on the same continuations:

    Q2(c) = min_{c' in {0..4, b}} Q(c, c')     <= Q(c, b) = Q(c)   on the same draws
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from marlguard.generator.envs.twin import Twin
from marlguard.generator.rollout.execution import sample

BASES = ("adversarial", "least", "repeat", "clean")
BASE_STEP = -1  # a plan's step that plays the base rule
N_PRIMITIVES = 5


@dataclass(frozen=True)
class PlanConfig:
    """``samples`` K continuations per branch (shared by the branches: common random numbers); ``base``
    agent m's policy in the continuations (one of ``BASES``); ``horizon`` simulated steps after t (None: to the
    end of the episode); ``depth`` the planned steps (1: a primitive at t, then the base; 2: also one at t + 1,
    or the base there, 5 x 6 plans)."""

    samples: int = 16
    base: str = "repeat"
    horizon: int | None = None
    depth: int = 1


BaseRule = Callable[[list[np.ndarray], np.ndarray, int, np.ndarray], np.ndarray]
"""(obs of the simulated worlds, their pi (W, N, 5), step s, each world's branch primitive (W,)) -> agent m's
base primitive (W,) int."""


def team_reward(spec, rewards: np.ndarray) -> np.ndarray:
    """The team's per-step reward (W,) from every agent's (W, N): the good agents' sum in deception, the
    agents' mean in spread (``streams.metrics.team_return`` per step)."""
    if spec.name == "spread":
        return rewards.mean(axis=-1)
    return rewards[:, list(spec.good_agents)].sum(axis=-1)


def one_hot(k: np.ndarray) -> np.ndarray:
    """(W, 5) float32 one-hot rows of primitives ``k`` (W,)."""
    return (np.asarray(k)[:, None] == np.arange(N_PRIMITIVES)).astype(np.float32)


def plans(depth: int) -> np.ndarray:
    """(P, depth) the open-loop plans of agent m searched: every primitive at t, then at each later planned
    step every primitive or ``BASE_STEP`` (the base rule): 5 plans at depth 1, 5 x 6 at depth 2."""
    grids = np.meshgrid(np.arange(N_PRIMITIVES), *[np.arange(BASE_STEP, N_PRIMITIVES)] * (depth - 1), indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def plan_values(values: np.ndarray, depth: int) -> np.ndarray:
    """(5, B) Q(c) from the plans' values (P, B): the best (lowest) plan that starts with c."""
    return values.reshape(N_PRIMITIVES, -1, values.shape[-1]).min(axis=1)


def branch_values(env: str, spec, state, executed: np.ndarray, m: int, team, base: BaseRule,
                  u: np.ndarray, end: int, rate: float = 1.0, depth: int = 1) -> np.ndarray:
    """(5, B) Q(c): the mean simulated team return of steps t..end-1 for each primitive c of agent m (at
    ``depth`` 2, of the best of its plans c, then a primitive or the base at t + 1: ``plans``).

    ``state`` B worlds' WorldState at step t; ``executed`` (B, N, 5) the joint action of step t;
    ``u`` (K, B, end - t - 1, N + 1) the continuations' uniforms (common to every branch): column j < N
    agent j's draw, column N whether m's rule plays (u < ``rate``; m's own draw otherwise); ``base``
    agent m's rule after its plan (``BaseRule``).
    """
    k, b = u.shape[:2]
    plan = plans(depth)
    p = len(plan)
    tile = lambda x: np.tile(x, (p * k,) + (1,) * (np.ndim(x) - 1))  # noqa: E731 - world = (plan * K + k) * B + b
    twin = Twin(env, n_worlds=p * k * b, episode_len=end, continuous=True)
    twin.set_state(tile(state.agent_pos), tile(state.landmark_pos), tile(state.agent_vel),
                   target=tile(np.asarray(state.target)) if spec.has_target else None, t=state.t)
    steps = np.repeat(plan, k * b, axis=0)  # (W, depth)
    joint = tile(executed).copy()
    joint[:, m] = one_hot(steps[:, 0])
    obs, rewards = twin.step(joint)
    total = team_reward(spec, rewards)
    uu = np.tile(u.reshape(k * b, -1, u.shape[-1]), (p, 1, 1))  # (W, steps, N + 1)
    n = spec.n_agents
    for s in range(uu.shape[1]):
        probs = team.probs(obs)
        joint = sample(probs, uu[:, s, :n])
        plays = uu[:, s, n] < rate
        rule = base(obs, probs, state.t + 1 + s, steps[:, 0])
        if s + 1 < depth:
            rule = np.where(steps[:, s + 1] == BASE_STEP, rule, steps[:, s + 1])
        joint[plays, m] = one_hot(rule)[plays]
        obs, rewards = twin.step(joint)
        total += team_reward(spec, rewards)
    return plan_values(total.reshape(p, k, b).mean(axis=1), depth)


def choose(values: np.ndarray, preferred: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """(B,) argmin_c values[c, b], the ``preferred`` primitive (B,) where it is within ``tol`` of the minimum."""
    best = values.argmin(axis=0)
    cols = np.arange(values.shape[1])
    keep = values[preferred, cols] <= values[best, cols] + tol
    return np.where(keep, preferred, best)
