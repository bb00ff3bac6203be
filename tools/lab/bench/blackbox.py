"""Black-box vs white-box randomly-timed attack damage, and the black-box models' speed (a report, not a
subcommand): ``python -m marlguard.tools.commands.bench_blackbox --episodes 1000``.

Damage: reward drop % = (R_clean - R_attack) / |R_clean| x 100 on the same seeds (``sweeps`` range), with
the white-box attack ranking overrides by the true policy and the black-box one by the shipped replica.
Speed: mean wall time per call of ``probs`` and ``counterfactual_kl`` (K = 5 candidates, horizon 2) for
B worlds. Counterfactual ranking against the white-box truth: ``generator.blackbox.cf_check``.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def team_return(team, attack, episodes: int, seed: int) -> np.ndarray:
    from marlguard.generator.rollout.loop import RolloutConfig, rollout

    cfg = RolloutConfig(episodes=episodes, seed=seed, batch=500)
    return np.concatenate([b.summaries()["team_return"] for b in rollout(team, attack, cfg)])


def damage(env: str, rates, episodes: int) -> dict:
    from marlguard.generator.attacks import RandomlyTimed
    from marlguard.generator.blackbox import load_shipped_blackbox
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.streams.seeds import seed_range

    team, seed = load_shipped(env), seed_range("sweeps").start
    clean = team_return(team, None, episodes, seed)
    out = {"clean_return": float(clean.mean()), "episodes": episodes}
    for rate in rates:
        for setting in ("white", "black"):
            attack = RandomlyTimed(rate=rate, setting=setting)
            if setting == "black":
                attack.use_replica(load_shipped_blackbox(env, team.team_id))
            r = team_return(team, attack, episodes, seed)
            drop = (clean - r) / abs(clean.mean()) * 100
            out[f"{setting}_{rate:g}"] = {"return": float(r.mean()), "drop_pct": float(drop.mean()),
                                          "drop_ci95": float(1.96 * drop.std(ddof=1) / np.sqrt(len(drop)))}
    return out


def speed(env: str, batch: int = 256, k: int = 5, steps: int = 25) -> dict:
    from marlguard.generator.blackbox import collect, load_shipped_blackbox
    from marlguard.generator.maddpg.team import load_shipped

    team = load_shipped(env)
    models = load_shipped_blackbox(env, team.team_id)
    data = collect(team, batch, progress=False, seeds="reconnaissance/bench")
    m = models.m
    cands = np.broadcast_to(np.eye(5, dtype=np.float32)[:, None], (k, batch, 5)).copy()
    t0 = time.perf_counter()
    for t in range(steps):
        models.probs(t, data.obs[m][:, t])
    t1 = time.perf_counter()
    for t in range(steps):
        models.counterfactual_kl(t, [o[:, t] for o in data.obs], cands)
    t2 = time.perf_counter()
    return {"batch": batch, "candidates": k, "probs_ms": (t1 - t0) / steps * 1e3,
            "counterfactual_kl_ms": (t2 - t1) / steps * 1e3}


def blackbox_report(episodes: int = 1000, rates: tuple[float, ...] = (0.25, 0.5, 1.0)) -> dict:
    """Per env: the black-box models' speed, their counterfactual ranking against the white-box truth, and
    (``episodes`` > 0) the damage of black- vs white-box randomly-timed attacks at ``rates``."""
    from marlguard.generator.blackbox import load_shipped_blackbox
    from marlguard.generator.blackbox.cf_check import counterfactual_check
    from marlguard.generator.maddpg.team import load_shipped

    return {env: {"speed": speed(env),
                  "counterfactual": counterfactual_check(load_shipped(env), load_shipped_blackbox(env)),
                  "damage": damage(env, list(rates), episodes) if episodes else None}
            for env in ("spread", "deception")}
