"""How far can any detector go on the random attack (issue 14): the Neyman-Pearson bound on episode detection.

The random attack (generator/attacks/random_timed.py) overrides the compromised agent c at each step with
probability rho, independently; under sampled execution the override is the one-hot of the least-preferred
primitive lp_c,t = argmin_k pi_c(k | o_c,t) (``least_preferred``: a stable argsort, the first minimum), else
the agent plays a ~ pi_c(. | o_c,t). The environment's transitions and the other agents' actions have the
same law under both hypotheses, so the episode likelihood ratio of "agent i attacked" against clean is

    L_i = prod_t [(1 - rho) + rho 1[a_i,t = lp_i,t] / pi_i(a_i,t | o_i,t)],

and for a compromised agent unknown to the defender (uniform over the N good agents)

    LR = (1 / N) sum_i L_i        (the "known" bound uses L_c of the true agent instead).

By the Neyman-Pearson lemma, thresholding LR at its (1 - alpha) quantile over clean episodes is the most
powerful episode test at clean rate alpha: no detector, sequential or not, alarms on more attacked episodes
at that clean rate (a sequential detector's "detected" also requires the alarm at or after the first
override, so its figure is at most this). Computed with the team's true pi (the lab holds the team, as the
white-box reference R: reference.py).
"""

from __future__ import annotations

import numpy as np

from marlguard.streams.envspec import ACTION_DIM

CHUNK = 1 << 16


def log_factors(team, ds, rho: float) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """(per row and good agent log[(1 - rho) + rho 1[a = lp] / pi(a)] (R, N), the rows' dense episode ids,
    the good agents' environment indices)."""
    spec = ds.spec
    good = tuple(spec.good_agents)
    obs = [ds.obs(i) for i in range(spec.n_agents)]
    actions = ds.actions().reshape(len(ds), spec.n_agents, ACTION_DIM)[:, list(good)]
    out = np.empty((len(ds), len(good)))
    for start in range(0, len(ds), CHUNK):
        rows = slice(start, start + CHUNK)
        pi = np.asarray(team.probs([o[rows] for o in obs]), np.float64)[:, list(good)]
        a = actions[rows].argmax(axis=-1)
        p_a = np.take_along_axis(pi, a[..., None], axis=-1)[..., 0] / pi.sum(axis=-1)
        lp = np.argsort(pi, axis=-1, kind="stable")[..., 0]
        out[rows] = np.log((1.0 - rho) + rho * (a == lp) / np.maximum(p_a, 1e-300))
    keys = np.char.add(np.asarray(ds.column("run")).astype(str), "/" + np.asarray(ds.column("episode")).astype(str))
    _, episode = np.unique(keys, return_inverse=True)
    return out, episode, good


def episode_log_lr(team, ds, rho: float, known: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(per episode log LR of the module docstring, its episode id); ``known``: the log L_c of that agent."""
    f, episode, good = log_factors(team, ds, rho)
    n = int(episode.max()) + 1
    per_agent = np.zeros((n, len(good)))
    np.add.at(per_agent, episode, f)
    if known is not None:
        return per_agent[:, good.index(known)], np.arange(n)
    top = per_agent.max(axis=1, keepdims=True)
    return (top[:, 0] + np.log(np.exp(per_agent - top).mean(axis=1))), np.arange(n)


def attacked_episodes(ds) -> np.ndarray:
    """Per episode (the dense ids of :func:`log_factors`) whether it holds at least one override."""
    keys = np.char.add(np.asarray(ds.column("run")).astype(str), "/" + np.asarray(ds.column("episode")).astype(str))
    _, episode = np.unique(keys, return_inverse=True)
    hit = np.zeros(int(episode.max()) + 1, bool)
    np.logical_or.at(hit, episode, np.asarray(ds.column("overridden"), bool))
    return hit


def np_bound(team, clean, attacked, rho: float, alpha: float = 0.01, known: int | None = None) -> dict:
    """The bound: threshold b = the (1 - alpha) quantile ("higher") of clean episodes' log LR, and the share
    of ``attacked`` episodes with >= 1 override whose log LR exceeds b."""
    clean_llr, _ = episode_log_lr(team, clean, rho, known)
    att_llr, _ = episode_log_lr(team, attacked, rho, known)
    hit = attacked_episodes(attacked)
    b = float(np.quantile(clean_llr, 1.0 - alpha, method="higher"))
    above = att_llr[hit] > b
    return {"threshold": b, "clean_episodes": len(clean_llr), "clean_above": float(np.mean(clean_llr > b)),
            "attacked_episodes": int(hit.sum()), "detected": float(above.mean()), "detected_n": int(above.sum())}
