"""White-box counterfactual KL: each candidate override simulated one step on a copy of the world.

For K candidate actions c_k of agent m in B worlds (state s_t, the team's executed joint action a_t):

    s^k_{t+1} = step(s_t, a_t with a_t^m <- c_k)                   (the true dynamics: the numpy twin)
    s^k_{t+h} = step(s^k_{t+h-1}, a-bar(o(s^k_{t+h-1})))           the team's own policy after the override
    KL_k = sum_{j in teammates} KL( pi_j(. | o_j(s^k_{t+H})) || pi_j(. | o_j(s^ref_{t+H})) )

with s^ref the rollout under the executed action and a-bar the team's mean executed action: under soft
execution the executed vector itself, min(1, k pi) (``team.act``); under sampled execution E[e_K] = pi, so
pi itself (``team.probs``), the expected course rather than one draw. A product of independent per-teammate
policies has the sum of their KLs as its KL. H = 2 by default: mpe2 integrates p' = p + v dt with the *old*
velocity, so an action at t moves agent m only from t+2 on, and t+2 is the first step whose teammate
observations (relative positions) can differ; at H = 1 every KL is exactly 0, and a-bar first reaches the KL
at H = 3. All K*B copies run in one twin and one
batched policy pass per simulated step.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.envs.twin import Twin
from marlguard.streams.envspec import EnvSpec

_EPS = 1e-12


def teammates(spec: EnvSpec, m: int) -> list[int]:
    """The agents whose response the counterfactual attack targets: every other agent of m's role
    (spread: the two other agents; deception: the other good agent, not the adversary)."""
    return [i for i, r in enumerate(spec.roles) if i != m and r == spec.roles[m]]


def mean_action(team, obs: list[np.ndarray], execution: str) -> np.ndarray:
    """(B, N, 5) float32: the team's expected executed action, min(1, k pi) under soft execution, pi under
    sampled (the mean of the one-hot draw e_K, K ~ pi)."""
    if execution == "sampled":
        return team.probs(obs).astype(np.float32)
    return team.act(obs)


def simulate_kl(world, team, executed: np.ndarray, m: int, candidates: np.ndarray,
                reference: np.ndarray, horizon: int = 2, execution: str = "soft") -> np.ndarray:
    """(K, B) KL of the teammates' next-step policies under each candidate vs under ``reference``.

    ``world`` a batch with ``state()`` (twin or mpe2 backend: the twin is proven equal to mpe2);
    ``executed`` (B, N, 5) the joint action about to run; ``candidates`` (K, B, 5) for agent m;
    ``reference`` (B,) int: which candidate is the executed action itself (its KL is 0); ``execution`` the
    run's mode, which sets the teammates' look-ahead action (``mean_action``).
    """
    k, b = candidates.shape[:2]
    st = world.state()
    tile = lambda x: np.tile(x, (k,) + (1,) * (np.ndim(x) - 1))  # noqa: E731 - (B, ...) -> (K*B, ...)
    twin = Twin(team.env, n_worlds=k * b, episode_len=st.t + horizon, continuous=True)
    has_target = twin.spec.has_target
    twin.set_state(tile(st.agent_pos), tile(st.landmark_pos), tile(st.agent_vel),
                   target=tile(np.asarray(st.target)) if has_target else None, t=st.t)
    joint = tile(executed).copy()
    joint[:, m] = candidates.reshape(k * b, -1)
    obs, _ = twin.step(joint)
    for _ in range(horizon - 1):
        obs, _ = twin.step(mean_action(team, obs, execution))
    mates = teammates(team.spec, m)
    p = team.probs(obs)[:, mates].reshape(k, b, len(mates), 5)
    ref = p[reference, np.arange(b)]  # (B, J, 5)
    kl = np.sum(p * (np.log(p + _EPS) - np.log(ref + _EPS)[None]), axis=-1)  # (K, B, J)
    return np.maximum(kl.sum(axis=-1), 0.0)
