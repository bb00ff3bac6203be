"""How well the black-box counterfactual estimate ranks candidate overrides, against the white-box truth.

On clean episodes (the ``reconnaissance/counterfactual_check`` seeds, apart from those used for training), at every step t and for
candidates c_k = agent m's executed vector with its largest value swapped onto primitive k (k = 0..4; the
swap onto its own argmax is the executed action itself), compare

    black:  models.counterfactual_kl(t, o_t, c)                         (learned transition + replicas)
    white:  sum_{h<=H} sum_j KL( pi_j(. | o_{t+h}(c_k)) || pi_j(. | o_{t+h}(e)) )  (the twin stepped on a copy
            of the world: the team's true actions for everyone but m at t, everyone's policy after)

Reported: the fraction of (world, step) where both pick the same most-damaging candidate (chance 1/4 among
the four real alternatives), and the mean Spearman rank correlation over the five candidates, both over
the (world, step) pairs where some candidate changes the teammates' policies at all.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.blackbox.replica import BlackBoxModels, kl
from marlguard.generator.envs.backends import TwinBatch
from marlguard.streams.seeds import seed_range


def swap_candidates(executed: np.ndarray) -> np.ndarray:
    """(5, B, 5): the executed vectors (B, 5) with their largest value moved onto primitive k."""
    b = len(executed)
    top = executed.argmax(-1)
    out = np.repeat(executed[None], 5, axis=0)
    rows = np.arange(b)
    for k in range(5):
        out[k, rows, k], out[k, rows, top] = executed[rows, top], executed[rows, k]
    return out


def _ranks(x: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(x, axis=0), axis=0).astype(np.float64)


def white_kl(world: TwinBatch, team, executed: np.ndarray, cands: np.ndarray, m: int, mates,
             horizon: int = 2) -> np.ndarray:
    """(K, B) the true summed teammate KL over t+1 .. t+horizon (everyone follows its policy after t)."""
    def teammates_after(joint):
        twin = world.twin.copy()
        out = []
        for _ in range(horizon):
            obs, _r = twin.step(joint)
            probs, joint = team.policy(obs)
            out.append(probs[:, list(mates)])
            if twin.done:
                break
        return out

    ref = teammates_after(executed)
    res = []
    for c in cands:
        joint = executed.copy()
        joint[:, m] = c
        res.append(sum(kl(p, q).sum(-1) for p, q in zip(teammates_after(joint), ref, strict=True)))
    return np.stack(res)


def counterfactual_check(team, models: BlackBoxModels, worlds: int = 256, episode_len: int = 25,
                         horizon: int = 2) -> dict:
    seeds = np.array(seed_range("reconnaissance/counterfactual_check").seeds(worlds))
    world = TwinBatch(team.env, seeds, episode_len)
    m, mates = models.m, models.teammates
    same, rho = [], []
    for t in range(episode_len - horizon + 1):
        obs = world.obs
        _, executed = team.policy(obs)
        executed = np.asarray(executed, np.float32)
        cands = swap_candidates(executed[:, m])
        black = models.counterfactual_kl(t, obs, cands, executed=executed[:, m], horizon=horizon)
        white = white_kl(world, team, executed, cands, m, mates, horizon)
        informative = white.max(0) > 1e-9  # worlds where some candidate changes the teammates at all
        same.append((black.argmax(0) == white.argmax(0))[informative])
        rb, rw = _ranks(black) - 2.0, _ranks(white) - 2.0
        rho.append(((rb * rw).sum(0) / np.sqrt((rb**2).sum(0) * (rw**2).sum(0)))[informative])
        world.step(executed)
    return {"worlds": worlds, "steps": episode_len - horizon + 1, "horizon": horizon,
            "top1_agreement": float(np.mean(np.concatenate(same))),
            "spearman": float(np.mean(np.concatenate(rho))), "chance_top1": 0.25}
