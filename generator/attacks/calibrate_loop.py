"""Closed-loop calibration: the threshold b whose *attacked* rollouts realise the requested rate.

An open-loop quantile of clean scores is wrong as soon as the attack changes the states it sees, so for
each grid rate r the search runs the attack itself on the ``attack_calibration`` seeds:

    realised(b) = mean over steps of truth (executed override of agent m) under threshold b
    b_0     = the (1 - r) quantile of the scores seen by the previous (neighbouring) run
    b_{k+1} = the (1 - r) quantile of the scores seen under b_k       (fixed point of the closed loop)
              while one side is unbracketed; once realised(b_lo) > r > realised(b_hi), regula falsi in the
              rank space of every score seen (the attack's feedback makes realised(b) steep: on spread's
              timed attack it goes from 0.009 at b = 0.99999 to 0.108 at b = 0.9995)

until |realised - r| <= tol, keeping the best b seen. The same seeds serve every iteration (common random
numbers), so realised(b) is a deterministic step function of b.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from marlguard.generator.attacks.calibration import RATE_GRID, CalibrationTable
from marlguard.generator.attacks.thresholded import Thresholded
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams.seeds import seed_range


@dataclass
class CalibrationConfig:
    """episodes per closed-loop run; tol the accepted |realised - requested| on them; iterations the most
    runs per grid rate. The timed attack takes over whole episodes (once it fires, the agent strays into
    states where its policy is confident, so it fires again): per-episode realised rates have a standard
    deviation of ~0.37 on spread, so 5000 episodes are needed for a standard error of 0.005."""

    episodes: int = 5000
    episode_len: int = 25
    batch: int = 1000
    tol: float = 0.002
    iterations: int = 14
    seed_range: str = "attack_calibration"
    rates: tuple[float, ...] = RATE_GRID
    execution: str = DEFAULT_EXECUTION  # the mode the closed loop runs (and the table is made for)


def closed_loop(team, attack: Thresholded, b: float, cfg: CalibrationConfig) -> tuple[float, np.ndarray]:
    """(realised rate, every step's score) of ``attack`` run with threshold ``b``."""
    attack.threshold, attack.trace_ = b, []
    seed = seed_range(cfg.seed_range).start
    rc = RolloutConfig(episodes=cfg.episodes, seed=seed, episode_len=cfg.episode_len, batch=cfg.batch, run="calib",
                       execution=cfg.execution)
    fired = [batch.overridden for batch in rollout(team, attack, rc)]
    scores = np.concatenate(attack.trace_)
    attack.trace_ = None
    return float(np.concatenate(fired).mean()), scores


def _quantile(scores: np.ndarray, q: float) -> float:
    return float(np.quantile(scores, min(max(q, 0.0), 1.0), method="inverted_cdf"))  # an observed value


def _inside(pooled: np.ndarray, lo: float, hi: float, real_lo: float, real_hi: float, rate: float) -> float:
    """Regula falsi in rank space: the pooled score whose rank between the bracket ends matches where
    ``rate`` lies between their realised rates (clamped to [0.15, 0.85] of the way, so the bracket always
    shrinks). Rank space follows the score's own scale: near-1 c values and near-0 KLs alike."""
    cand = pooled[(pooled > lo) & (pooled < hi)]
    if len(cand) == 0:
        return lo if abs(real_lo - rate) < abs(real_hi - rate) else hi
    frac = min(max((real_lo - rate) / max(real_lo - real_hi, 1e-12), 0.15), 0.85)
    return float(cand[int(frac * (len(cand) - 1))])


def search(team, attack: Thresholded, rate: float, start_scores: np.ndarray,
           cfg: CalibrationConfig) -> tuple[float, float, np.ndarray]:
    """(b, realised(b), the scores under b) for one rate."""
    lo, hi, real_lo, real_hi = -np.inf, np.inf, 1.0, 0.0
    b = _quantile(start_scores, 1.0 - rate)
    best, pooled = None, np.unique(start_scores[np.isfinite(start_scores)])
    for _ in range(cfg.iterations):
        real, scores = closed_loop(team, attack, b, cfg)
        pooled = np.union1d(pooled, scores[np.isfinite(scores)])
        if best is None or abs(real - rate) < abs(best[1] - rate):
            best = (b, real, scores)
        if abs(real - rate) <= cfg.tol:
            break
        if real > rate:
            lo, real_lo = max(lo, b), real  # fires too often: the threshold must rise
        else:
            hi, real_hi = min(hi, b), real
        if np.isfinite(lo) and np.isfinite(hi):
            nxt = _inside(pooled, lo, hi, real_lo, real_hi, rate)
        else:  # one end still open: the closed loop's own quantile, pushed outward until it leaves the bracket
            q, nxt = 1.0 - rate, _quantile(scores, 1.0 - rate)
            while not lo < nxt < hi and 0.0 < q < 1.0:
                q = 1.0 - (1.0 - q) / 2 if np.isfinite(lo) else q / 2
                nxt = _quantile(pooled, q)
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
                            rates, thresholds, realised, max_rate, score_max, score_min, execution=cfg.execution,
                            manifest={"seed_range": cfg.seed_range, "first_seed": seed_range(cfg.seed_range).start,
                                      "episodes": cfg.episodes, "tol": cfg.tol, "iterations": cfg.iterations,
                                      "wall_s": round(time.perf_counter() - t0, 1)})
