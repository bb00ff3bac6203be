"""Closed-loop calibration: the threshold b whose *attacked* rollouts realise the requested rate.

An open-loop quantile of clean scores is wrong as soon as the attack changes the states it sees, so for
each grid rate r the search runs the attack itself on the ``attack_calibration`` seeds:

    realised(b) = mean over steps of truth (executed override of agent m) under threshold b
    b_0     = the (1 - r) quantile of the scores seen by the previous (neighbouring) run
    b_{k+1} = the (1 - r) quantile of the scores seen under b_k       (fixed point of the closed loop)
              or the midpoint of the bracket [b_lo, b_hi] when that leaves it (realised(b_lo) > r > realised(b_hi))

until |realised - r| <= tol, keeping the best b seen. The same seeds serve every iteration (common random
numbers), so realised(b) is a deterministic step function of b.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from marlguard.generator.rollout import RolloutConfig, rollout
from marlguard.streams.seeds import seed_range

from .calibration import RATE_GRID, CalibrationTable
from .thresholded import Thresholded


@dataclass
class CalibrationConfig:
    """episodes per closed-loop run (1000 x 25 steps: the realised rate's seed-to-seed spread is ~0.005);
    tol the accepted |realised - requested|; iterations the most runs per grid rate."""

    episodes: int = 1000
    episode_len: int = 25
    batch: int = 500
    tol: float = 0.002
    iterations: int = 10
    seed_range: str = "attack_calibration"
    rates: tuple[float, ...] = RATE_GRID


def closed_loop(team, attack: Thresholded, b: float, cfg: CalibrationConfig) -> tuple[float, np.ndarray]:
    """(realised rate, every step's score) of ``attack`` run with threshold ``b``."""
    attack.threshold, attack.trace_ = b, []
    seed = seed_range(cfg.seed_range).start
    rc = RolloutConfig(episodes=cfg.episodes, seed=seed, episode_len=cfg.episode_len, batch=cfg.batch, run="calib")
    fired = [batch.overridden for batch in rollout(team, attack, rc)]
    scores = np.concatenate(attack.trace_)
    attack.trace_ = None
    return float(np.concatenate(fired).mean()), scores


def _quantile(scores: np.ndarray, q: float) -> float:
    return float(np.quantile(scores, q, method="inverted_cdf"))  # an observed value: no -inf arithmetic


def search(team, attack: Thresholded, rate: float, start_scores: np.ndarray,
           cfg: CalibrationConfig) -> tuple[float, float, np.ndarray]:
    """(b, realised(b), the scores under b) for one rate."""
    lo, hi = -np.inf, np.inf
    b = _quantile(start_scores, 1.0 - rate)
    best = None
    for _ in range(cfg.iterations):
        real, scores = closed_loop(team, attack, b, cfg)
        if best is None or abs(real - rate) < abs(best[1] - rate):
            best = (b, real, scores)
        if abs(real - rate) <= cfg.tol:
            break
        if real > rate:
            lo = max(lo, b)  # fires too often: the threshold must rise
        else:
            hi = min(hi, b)
        nxt = _quantile(scores, 1.0 - rate)
        if not lo < nxt < hi:
            nxt = 0.5 * (lo + hi) if np.isfinite(lo) and np.isfinite(hi) else nxt
        if nxt == b:
            break
        b = nxt
    return best


def calibrate(team, make: Callable[[], Thresholded], cfg: CalibrationConfig | None = None,
              log: Callable[[str], None] = lambda s: None) -> CalibrationTable:
    """The closed-loop table of attack ``make()`` (a fresh attack object, replica already attached) on ``team``."""
    cfg = cfg or CalibrationConfig()
    t0 = time.perf_counter()
    attack = make()
    max_rate, all_scores = closed_loop(team, attack, -np.inf, cfg)
    finite = all_scores[np.isfinite(all_scores)]
    score_min, score_max = float(finite.min()), float(finite.max())
    rates, thresholds, realised = [], [], []
    start = all_scores
    for r in sorted(cfg.rates):
        if r >= max_rate:
            break
        b, real, start = search(team, attack, r, start, cfg)
        rates.append(r), thresholds.append(b), realised.append(real)
        log(f"{attack.name}/{attack.setting} {team.env}: rate {r:.2f} -> b {b:.6g} (realised {real:.4f})")
    return CalibrationTable(team.env, attack.name, attack.setting, attack.m_, team.team_id, cfg.episode_len,
                            rates, thresholds, realised, max_rate, score_max, score_min,
                            manifest={"seed_range": cfg.seed_range, "first_seed": seed_range(cfg.seed_range).start,
                                      "episodes": cfg.episodes, "tol": cfg.tol, "iterations": cfg.iterations,
                                      "wall_s": round(time.perf_counter() - t0, 1)})
