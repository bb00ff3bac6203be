"""When the black-box counterfactual fires, against when the white-box one would: its per-step ranking and damage.

On clean episodes of the ``attack_calibration`` range from index ``OFFSET`` on (beyond every calibration's
episodes; never the sweeps' or test seeds), at every step t the counterfactual attack's step score

    score_t = max_{c in C(a_t^m), c != a_t^m} KL_c       (the score its threshold compares)

is computed by the white-box rule (``world_kl.simulate_kl``: the true policy on copies of the world) and by
the black-box rules (the learned models: through the transition MLP against the replica's own action, as
before, and ``shifted``, through the learned action effect against the executed action). Reported per
black-box rule over every (episode, step): the Spearman correlation with the white score, the share of the
white score's top quarter found in the black score's top quarter, and the mean score per step t.

``damage``: for a rate r, the threshold searched in closed loop (``calibrate_loop.search``) on the first
``calibration`` episodes of ``attack_calibration``, then the paired reward drop against the clean team on
``episodes`` episodes from ``OFFSET`` on: what each rule does with its own threshold, on episodes it was not
calibrated on.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.override import top_swaps
from marlguard.generator.attacks.world_kl import simulate_kl
from marlguard.generator.envs.backends import make_batch
from marlguard.generator.rollout.execution import DEFAULT_SECRET, draws, sample
from marlguard.streams.seeds import seed_range

OFFSET = 50_000  # first attack_calibration episode index used here (calibrations use the first few thousand)
RULES = ("before", "shifted")


def _seeds(episodes: int) -> np.ndarray:
    start = seed_range("attack_calibration").start + OFFSET
    return np.arange(start, start + episodes, dtype=np.int64)


def step_scores(team, models, episodes: int = 200, episode_len: int = 25) -> dict[str, np.ndarray]:
    """(episodes, T) step scores of the white rule and each black rule on clean sampled episodes."""
    seeds = _seeds(episodes)
    u = draws(seeds, team.spec.n_agents, episode_len, DEFAULT_SECRET)
    world = make_batch("twin", team.env, seeds, episode_len)
    m, out = models.m, {k: [] for k in ("white", *RULES)}
    try:
        for t in range(episode_len):
            obs = world.obs
            probs, _ = team.policy(obs)
            ex = sample(probs, u[:, :, t])
            cands, differs = top_swaps(ex[:, m])
            white = simulate_kl(world, team, ex, m, cands, np.argmax(ex[:, m], -1), execution="sampled")
            before = models.counterfactual_kl(t, obs, cands)
            shifted = models.counterfactual_kl(t, obs, cands, executed=ex[:, m], shifted=True)
            for rule, kl in (("white", white), ("before", before), ("shifted", shifted)):
                out[rule].append(np.where(differs, kl, -np.inf).max(0))
            world.step(ex)
    finally:
        world.close()
    return {k: np.stack(v, axis=1) for k, v in out.items()}


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = (np.argsort(np.argsort(v)).astype(np.float64) for v in (x, y))
    return float(np.corrcoef(rx, ry)[0, 1])


def ranking(scores: dict[str, np.ndarray]) -> dict[str, dict]:
    """Per black rule: Spearman with the white score, top-quarter overlap, mean score per step."""
    w = scores["white"].ravel()
    top = w >= np.quantile(w, 0.75)
    out = {"white": {"per_step_mean": np.round(scores["white"].mean(0), 5).tolist()}}
    for rule in RULES:
        b = scores[rule].ravel()
        out[rule] = {"spearman": round(_spearman(w, b), 3),
                     "top_quarter_overlap": round(float(top[b >= np.quantile(b, 0.75)].mean()), 3),
                     "per_step_mean": np.round(scores[rule].mean(0), 5).tolist()}
    return out


def damage(team, models, rate: float, episodes: int = 400, calibration: int = 300) -> dict[str, dict]:
    """Per black rule: its closed-loop threshold for ``rate`` and the paired drop on held-out episodes."""
    from marlguard.generator.attacks import make_attack
    from marlguard.generator.attacks.calibrate_loop import CalibrationConfig, closed_loop, search
    from marlguard.generator.rollout.effect import _run, paired_drop

    cfg = CalibrationConfig(episodes=calibration, tol=0.006, iterations=8, execution="sampled")
    first = int(_seeds(1)[0])
    clean = _run(team, None, episodes, first, 25, "sampled")
    effect, out = models.effect, {}
    try:
        for rule in RULES:
            models.use_effect(effect if rule == "shifted" else None)
            attack = make_attack("counterfactual", rate, "black").use_replica(models)
            _, start = closed_loop(team, attack, -np.inf, cfg)
            b, real, _ = search(team, attack, rate, start, cfg)
            attack.threshold = b
            hit = _run(team, attack, episodes, first, 25, "sampled")
            drop, ci = paired_drop(clean["team_return"], hit["team_return"])
            out[rule] = {"threshold": b, "calibration_realised": round(real, 4),
                         "realised": round(float(hit["attack_rate"].mean()), 4),
                         "drop_pct": round(drop, 2), "drop_ci95": round(ci, 2)}
    finally:
        models.use_effect(effect)
    return out
