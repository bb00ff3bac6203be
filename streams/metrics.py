"""The shared definitions (ARCHITECTURE.md, "Definitions") that every report of both sides uses.

Positions are arrays of shape (..., n, 2); a leading "steps" axis is averaged over where a metric is a
per-step average.
"""

from __future__ import annotations

from itertools import permutations

import numpy as np

from marlguard.streams.envspec import EnvSpec, env_spec

OCCUPIED_RADIUS = 0.1
"""A landmark is occupied when its nearest agent is within this distance."""


def team_return(env: str | EnvSpec, agent_returns) -> float:
    """The team's return from each agent's episode reward sum.

    spread: ``R = (1/N) sum_i R_i`` (mean over agents); deception: ``R = sum_{i good} R_i`` (the adversary's
    reward is not the team's).
    """
    spec = env_spec(env) if isinstance(env, str) else env
    r = np.asarray(agent_returns, dtype=np.float64)
    if spec.name == "spread":
        return float(r.mean())
    return float(r[list(spec.good_agents)].sum())


def reward_drop(r_clean: float, r_attack: float) -> float:
    """Reward drop in percent: ``(R_clean - R_attack) / |R_clean| * 100`` (paired seeds)."""
    if r_clean == 0:
        raise ValueError("reward drop is undefined for a clean return of 0")
    return (r_clean - r_attack) / abs(r_clean) * 100.0


def normalised_drop(r_clean: float, r_attack: float, r_random: float) -> float:
    """``(R_clean - R_attack) / (R_clean - R_random)``: 0 = no harm, 1 = as bad as a random team."""
    if r_clean == r_random:
        raise ValueError("normalised drop is undefined when the clean and random returns are equal")
    return (r_clean - r_attack) / (r_clean - r_random)


def occupied_landmarks(agent_pos, landmark_pos) -> np.ndarray:
    """Per step, the number of landmarks whose nearest agent is within OCCUPIED_RADIUS.

    ``agent_pos`` (..., N, 2), ``landmark_pos`` (..., L, 2) -> (...,). Average it over steps for the
    episode figure (paper Table 1).
    """
    a = np.asarray(agent_pos, dtype=np.float64)
    lm = np.asarray(landmark_pos, dtype=np.float64)
    dist = np.linalg.norm(lm[..., :, None, :] - a[..., None, :, :], axis=-1)  # (..., L, N)
    return (dist.min(axis=-1) < OCCUPIED_RADIUS).sum(axis=-1)


def _sq_dist_to_target(pos, landmark_pos, target) -> np.ndarray:
    lm = np.asarray(landmark_pos, dtype=np.float64)
    tgt = np.take_along_axis(lm, np.asarray(target)[..., None, None].repeat(2, -1), axis=-2)  # (..., 1, 2)
    return ((np.asarray(pos, dtype=np.float64) - tgt) ** 2).sum(axis=-1)


def coop_dist(agent_pos, landmark_pos, target, spec: EnvSpec | str = "deception") -> np.ndarray:
    """Per step, the smallest squared distance of a good agent to the target landmark."""
    spec = env_spec(spec) if isinstance(spec, str) else spec
    good = np.asarray(agent_pos, dtype=np.float64)[..., list(spec.good_agents), :]
    return _sq_dist_to_target(good, landmark_pos, target).min(axis=-1)


def adversary_dist(agent_pos, landmark_pos, target, spec: EnvSpec | str = "deception") -> np.ndarray:
    """Per step, the adversary's squared distance to the target landmark."""
    spec = env_spec(spec) if isinstance(spec, str) else spec
    adv = np.asarray(agent_pos, dtype=np.float64)[..., list(spec.adversaries), :]
    return _sq_dist_to_target(adv, landmark_pos, target).min(axis=-1)


COVER_RADIUS = 0.25
"""deception: a landmark is covered by a good agent within this distance of it."""


def landmarks_covered(agent_pos, landmark_pos, good: tuple[int, ...], radius: float = COVER_RADIUS) -> np.ndarray:
    """deception's "both landmarks covered by different good agents": per state, whether some assignment of
    distinct good agents to the landmarks puts each landmark within ``radius`` of its own agent (so the
    adversary cannot tell the target from where the good agents stand).

    ``agent_pos`` (B, N, 2), ``landmark_pos`` (B, L, 2) -> (B,) bool. The episode figure ``deceive_frac`` is
    its mean over episodes at the final state s_T (generator/rollout/evaluate.py).
    """
    g = np.asarray(agent_pos, dtype=np.float64)[:, list(good)]  # (B, G, 2)
    lm = np.asarray(landmark_pos, dtype=np.float64)
    near = np.linalg.norm(lm[:, :, None, :] - g[:, None, :, :], axis=-1) < radius  # (B, L, G)
    n_lm = lm.shape[1]
    ok = np.zeros(len(g), dtype=bool)
    for perm in permutations(range(g.shape[1]), n_lm):
        ok |= np.all(near[:, np.arange(n_lm), list(perm)], axis=1)
    return ok


def episode_metrics(env: str, agent_pos, landmark_pos, target=None) -> dict:
    """The environment metrics of episodes: per-step values averaged over the states after each action.

    ``agent_pos`` (..., T, N, 2), ``landmark_pos`` (..., T, L, 2), ``target`` (..., T) for deception are
    the world states after actions 1..T (the original MADDPG benchmark, hence the paper's Table 1, counts
    them so; see :func:`states_after` to build them from records); any leading axes are episodes. spread -> {"occupied_landmarks"}; deception -> {"coop_dist",
    "adversary_dist"}; floats for one episode, arrays over the leading axes otherwise.
    """
    spec = env_spec(env)
    if spec.name == "spread":
        per_step = {"occupied_landmarks": occupied_landmarks(agent_pos, landmark_pos)}
    else:
        per_step = {"coop_dist": coop_dist(agent_pos, landmark_pos, target, spec),
                    "adversary_dist": adversary_dist(agent_pos, landmark_pos, target, spec)}
    out = {}
    for name, values in per_step.items():
        mean = np.asarray(values, dtype=np.float64).mean(axis=-1)
        out[name] = float(mean) if mean.ndim == 0 else mean
    return out


def states_after(before, final):
    """The states after each action: recorded states ``before`` (..., T, K, 2) shifted by one, ``final``
    (..., K, 2) appended: s_1, ..., s_T."""
    before, final = np.asarray(before, dtype=np.float64), np.asarray(final, dtype=np.float64)
    return np.concatenate([before[..., 1:, :, :], final[..., None, :, :]], axis=-3)


def attack_rate(overridden) -> float:
    """Realised attack rate: overridden steps / all steps of the episode."""
    flags = np.asarray(overridden, dtype=bool)
    return float(flags.mean()) if flags.size else 0.0


SECOND_BEST_PI = 0.05
"""A step's policy keeps a real alternative when its second-best primitive has at least this probability."""


def policy_entropy(probs) -> np.ndarray:
    """Per row, the entropy H(pi) = -sum_a pi(a) ln pi(a) of a policy's distribution (nats; 0 ln 0 = 0).

    ``probs`` (..., A) -> (...,); ln 5 = 1.609 is the uniform policy over the 5 primitives.
    """
    p = np.asarray(probs, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.where(p > 0, p * np.log(p), 0.0).sum(axis=-1)


def second_best(probs) -> np.ndarray:
    """Per row, the second-largest probability of a policy's distribution: (..., A) -> (...,)."""
    return np.sort(np.asarray(probs, dtype=np.float64), axis=-1)[..., -2]


def policy_spread(probs, threshold: float = SECOND_BEST_PI) -> dict[str, float]:
    """Over every row of ``probs`` (..., A): ``entropy`` = the mean H(pi) and ``second_best_share`` = the
    share of rows whose second-best primitive has pi >= ``threshold`` (how far a policy is from collapsed)."""
    p = np.asarray(probs, dtype=np.float64).reshape(-1, np.shape(probs)[-1])
    return {"entropy": float(policy_entropy(p).mean()),
            "second_best_share": float((second_best(p) >= threshold).mean()), "rows": int(len(p))}
