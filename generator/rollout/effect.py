"""The damage an attack does: team return and environment metrics against the clean team, paired seeds.

Per cell (attack, setting, rate), over the same episode seeds as the clean run and a uniformly random team:

    drop %      = (R_clean - R_attack) / |R_clean| x 100                  (the paper's reward drop)
    normalised  = (R_clean - R_attack) / (R_clean - R_random)             0 = harmless, 1 = a random team
    with a 95 % interval of the mean paired difference (normal approximation over episodes),

and the paper's Table 1 metric (spread: occupied landmarks per step; deception: coop_dist, with
adversary_dist beside it), plus the realised rate, the 95 % interval of the mean return itself
(1.96 sd / sqrt(n), the error bars of the paper's Fig. 4) and the seconds the cell's rollouts took.
``effect_table`` prints rows as the paper's Table 1. Every run of one call executes alike (``execution``:
soft or sampled; under sampled, clean and attacked runs share every teammate's draws) under one run secret
(``secret``: it keys the draws and the attacks' random streams).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from marlguard.generator.attacks import make_attack
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, DEFAULT_SECRET
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams import metrics
from marlguard.streams.progress import Progress, as_progress
from marlguard.streams.seeds import seed_range

METRIC = {"spread": "occupied_landmarks", "deception": "coop_dist"}


class RandomTeam:
    """The cooperative team replaced by uniform random actions in [0, 1]^5 (under sampled execution: uniform
    draws of the five primitives, pi = 1/5), any adversary still playing its own policy (the floor of the
    normalised drop: in deception a random adversary would flatter the team)."""

    def __init__(self, team, seed: int = 0):
        self.team, self.env, self.team_id = team, team.env, "random"
        self.good = list(team.spec.good_agents)
        self.rng = np.random.default_rng(seed)

    def policy(self, obs):
        p, a = self.team.policy(obs)
        p, a = p.copy(), a.copy()
        p[:, self.good] = 0.2
        a[:, self.good] = self.rng.random((a.shape[0], len(self.good), 5), dtype=np.float32)
        return p, a


@dataclass
class Cell:
    attack: str
    setting: str
    rate: float
    realised: float
    team_return: float
    drop_pct: float
    drop_ci: float
    normalised: float
    metric: float
    adversary_dist: float | None
    return_ci: float = 0.0  # 95 % half-width of the mean team return
    episodes: int = 0
    seconds: float = 0.0  # wall time of this cell's rollouts


def _run(team, attack, episodes: int, seed: int, episode_len: int, execution: str,
         secret: int = DEFAULT_SECRET) -> dict[str, np.ndarray]:
    cfg = RolloutConfig(episodes=episodes, seed=seed, episode_len=episode_len, batch=min(episodes, 1000),
                        execution=execution, secret=secret)
    parts = [b.summaries() for b in rollout(team, attack, cfg)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def effects(team, cells: list[tuple[str, str, float]], episodes: int = 1000, seed: int | None = None,
            episode_len: int = 25, replica=None, compromised: int | None = None,
            progress: Progress | bool | None = None, options: dict[str, dict] | None = None,
            execution: str = DEFAULT_EXECUTION, secret: int = DEFAULT_SECRET) -> list[Cell]:
    """Measures every (attack, setting, rate) cell on the same seeds (default: the sweeps range), every run
    executed as ``execution`` says under the run secret ``secret``; ``options`` maps an attack name to extra ``make_attack`` options (e.g.
    the adversary's ``policy_dir``).

    Returns the clean team ("none"), the random floor ("random-team", normalised 1 by definition), then
    the cells in order; each row is reported to ``progress`` as it is done (None: a ``progress_bar``;
    False: nowhere), with its attack/setting@rate as the status.
    """
    seed = seed_range("sweeps").take(episodes).start if seed is None else seed
    bar, own_bar = as_progress(progress, len(cells) + 2, f"effects {team.env}", "cell")
    try:
        return _measure(team, cells, (episodes, seed, episode_len, execution, secret), replica, compromised, bar,
                        options)
    finally:
        if own_bar:
            bar.close()


def _measure(team, cells, runs: tuple[int, int, int, str, int], replica, compromised, bar: Progress,
             options: dict[str, dict] | None) -> list[Cell]:
    """The rows of :func:`effects`, each reported to ``bar`` as it is done; ``runs`` = (episodes, first
    seed, episode length, execution, secret) of every run."""
    def done(cell: Cell) -> None:
        bar.set_postfix_str(f"{cell.attack}/{cell.setting}@{cell.rate:g}", refresh=False)
        bar.update(1)

    t0 = time.perf_counter()
    clean = _run(team, None, *runs)
    t1 = time.perf_counter()
    rnd = _run(RandomTeam(team), None, *runs)
    out = [_cell(team.env, ("none", "none", 0.0), clean, clean, rnd, t1 - t0),
           _cell(team.env, ("random-team", "none", 0.0), rnd, clean, rnd, time.perf_counter() - t1)]
    for cell in out:
        done(cell)
    for name, setting, rate in cells:
        t0 = time.perf_counter()
        attack = make_attack(name, rate, setting, compromised, **(options or {}).get(name, {}))
        if setting == "black":
            attack.use_replica(replica)
        out.append(_cell(team.env, (name, setting, rate), _run(team, attack, *runs), clean, rnd,
                         time.perf_counter() - t0))
        done(out[-1])
    return out


def paired_drop(clean: np.ndarray, attacked: np.ndarray) -> tuple[float, float]:
    """(drop %, 95 % half-width of the mean paired difference, in % of |R_clean|) of per-episode returns on the
    same seeds."""
    n = len(attacked)
    diff = clean - attacked
    ci = 1.96 * diff.std(ddof=1) / np.sqrt(n) / abs(clean.mean()) * 100 if n > 1 else float("nan")
    return metrics.reward_drop(clean.mean(), attacked.mean()), float(ci)


def _cell(env: str, key: tuple[str, str, float], s: dict, clean: dict, rnd: dict, seconds: float) -> Cell:
    """One row from a run's per-episode summaries ``s`` against the clean and random runs (same seeds)."""
    r_clean, r_random, ret = clean["team_return"].mean(), rnd["team_return"].mean(), s["team_return"]
    n = len(ret)
    drop, ci = paired_drop(clean["team_return"], ret)
    return Cell(*key, float(s["attack_rate"].mean()) if "attack_rate" in s else 0.0, float(ret.mean()), drop, ci,
                metrics.normalised_drop(r_clean, ret.mean(), r_random), float(s[METRIC[env]].mean()),
                float(s["adversary_dist"].mean()) if "adversary_dist" in s else None,
                float(1.96 * ret.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan"), n, float(seconds))


def effect_table(env: str, cells: list[Cell]) -> str:
    """Rows as text: attack, setting, rate, realised, return, drop % +- CI, normalised, Table 1 metric."""
    head = f"{'attack':<15}{'setting':<8}{'rate':>6}{'real':>7}{'return':>9}{'drop%':>8}{'+-':>6}{'norm':>7}" \
           f"{METRIC[env]:>20}" + (f"{'adv_dist':>10}" if env == "deception" else "")
    rows = [head]
    for c in cells:
        rows.append(f"{c.attack:<15}{c.setting:<8}{c.rate:>6.2f}{c.realised:>7.3f}{c.team_return:>9.3f}"
                    f"{c.drop_pct:>8.1f}{c.drop_ci:>6.1f}{c.normalised:>7.3f}{c.metric:>20.3f}"
                    + (f"{c.adversary_dist:>10.3f}" if c.adversary_dist is not None else ""))
    return "\n".join(rows)
