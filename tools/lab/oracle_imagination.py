"""Where the black-box oracle's imagination departs from the truth (issue 13): at fixed steps of clean
deception episodes, its imagined branch values beside the white oracle's true-world ones.

The clean team plays the first n episodes of the sweeps range (sampled execution, the run's draws) while the
black oracle's imagination watches agent m's observations and actions; at each step t of ``steps`` both
planners value the five primitives of agent m with K continuations each, base "repeat" at rate 1:

    Q^(c)  imagined (``imagined_plan``: m's observations, the replicas, the learned linear law)
    Q(c)   true (``rollout_plan``: the true state, the true team, the twin)

and the figures, means over the worlds: Q^(c*) and Q(c*) of the imagination's choice c* = argmin Q^ (the
imagined vs the true return of the chosen branch), |Q^ - Q| over the branches, the correlation of the
branches' Q^ and Q within a world (centred per world), how often c* is the true argmin, and the regret
Q(c*) - min_c Q(c) (true return the imagination's choice gives away, per step decided).

``true_policies``: a diagnostic no attacker has, the imagination's agents draw from the true team's pi on
the imagined observations instead of the replicas (what is left is the unknown draws of the others at t - 1
and t, and the dynamics): the replicas' share of the error is the difference.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.rollout_plan import branch_values
from marlguard.generator.envs.backends import make_batch
from marlguard.generator.rollout.execution import draws, sample
from marlguard.streams.seeds import seed_range


def imagination_check(team, models, steps: tuple[int, ...] = (2, 8, 14, 20), episodes: int = 100,
                      samples: int = 16, seed: int = 0, horizon: int | None = None,
                      true_policies: bool = False) -> list[dict]:
    """One row of the module doc's figures per step t of ``steps``; ``horizon`` H: the imagination values
    steps t .. t + H only (the oracle's ``horizon``), the truth always to the episode's end."""
    from marlguard.generator.attacks import make_attack

    spec = team.spec
    seeds = np.arange(seed_range("sweeps").start, seed_range("sweeps").start + episodes)
    world = make_batch("twin", spec.name, seeds, 25)
    u_run = draws(seeds, spec.n_agents, 25)
    attack = make_attack("oracle", 1.0, "black", samples=samples).use_replica(models)
    attack.begin(spec, seeds, 25, "sampled")
    imagination, m, rng = attack.imagination_, attack.m_, np.random.default_rng(seed)
    if true_policies:
        imagination.policy = team.probs
        imagination.begin(episodes)
    repeat = lambda obs, probs, s, branch: branch  # noqa: E731
    rows = []
    for t in range(max(steps) + 1):
        imagination.observe(t, world.obs[m])
        joint = sample(team.probs(world.obs), u_run[:, :, t])
        if t in steps:
            u = rng.random((samples, episodes, 25 - t + 1, spec.n_agents + 1))
            end = 25 if horizon is None else min(25, t + 1 + horizon)
            imagined = imagination.branch_values(t, np.arange(episodes), lambda pi_m, branch: branch,
                                                 u[:, :, : end - t + 1], end)
            true = branch_values(spec.name, spec, world.state(), joint, m, team, repeat, u[:, :, 2:], 25)
            rows.append(_figures(t, imagined, true))
        imagination.executed(joint[:, m])
        world.step(joint)
    return rows


def _figures(t: int, imagined: np.ndarray, true: np.ndarray) -> dict:
    cols = np.arange(imagined.shape[1])
    pick = imagined.argmin(axis=0)
    ci, ct = imagined - imagined.mean(0), true - true.mean(0)
    corr = (ci * ct).sum(0) / np.maximum(np.sqrt((ci ** 2).sum(0) * (ct ** 2).sum(0)), 1e-12)
    return {"t": t, "worlds": len(cols), "imagined_chosen": float(imagined[pick, cols].mean()),
            "true_chosen": float(true[pick, cols].mean()), "true_best": float(true.min(0).mean()),
            "abs_error": float(np.abs(imagined - true).mean()), "branch_corr": float(corr.mean()),
            "argmin_agreement": float((pick == true.argmin(0)).mean()),
            "regret": float((true[pick, cols] - true.min(0)).mean())}


def markdown(rows: list[dict]) -> str:
    lines = ["| policies | t | worlds | Q^ chosen | Q chosen (true) | min Q (true) | mean abs Q^ - Q | branch corr | "
             "argmin agree | regret |", "|" + "---|" * 10]
    lines += [f"| {r.get('policies', 'replicas')} | {r['t']} | {r['worlds']} | {r['imagined_chosen']:.2f} | {r['true_chosen']:.2f} | {r['true_best']:.2f} | "
              f"{r['abs_error']:.2f} | {r['branch_corr']:.2f} | {r['argmin_agreement']:.2f} | {r['regret']:.3f} |"
              for r in rows]
    return "\n".join(lines)
