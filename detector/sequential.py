"""An episode-level sequential detector: CUSUM over a per-step score (as Kazari et al. 2025).

For the steps t = 0, 1, ... of one episode with scores s_t (the predictive surprise, or any model's score),

    S_{-1} = 0,   S_t = max(0, S_{t-1} + s_t - k),   alarm at the first t with S_t > h,

one alarm per episode, as early as the evidence allows. ``k`` (the drift allowance) is a high quantile of
clean validation step scores, so normal steps pull S back to 0; ``h`` is calibrated on clean validation
*episodes*: the (1 - alpha) quantile of max_t S_t, so at most ``alpha`` of clean episodes ever alarm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def cusum_paths(scores: np.ndarray, episode: np.ndarray, t: np.ndarray, k: float) -> np.ndarray:
    """S_t for every row (rows in any order; each episode's steps taken in t order)."""
    out = np.empty(len(scores))
    order = np.lexsort((t, episode))
    s = 0.0
    last = None
    for row in order:
        if episode[row] != last:
            s, last = 0.0, episode[row]
        s = max(0.0, s + float(scores[row]) - k)
        out[row] = s
    return out


def first_alarms(paths: np.ndarray, episode: np.ndarray, t: np.ndarray, h: float) -> dict[int, int]:
    """Episode -> the step of its one alarm (episodes without an alarm are absent)."""
    alarms: dict[int, int] = {}
    for row in np.flatnonzero(paths > h):
        e, step = int(episode[row]), int(t[row])
        if step < alarms.get(e, 1 << 62):
            alarms[e] = step
    return alarms


@dataclass
class Cusum:
    """CUSUM with drift ``k`` and threshold ``h`` over the scores of model ``base``."""

    base: str
    k: float = 0.0
    h: float = 0.0
    drift_quantile: float = 0.9
    alpha: float = 0.01

    def fit(self, scores: np.ndarray, episode: np.ndarray, t: np.ndarray) -> Cusum:
        """Calibrates k and h on clean validation rows."""
        self.k = float(np.quantile(scores, self.drift_quantile))
        paths = cusum_paths(scores, episode, t, self.k)
        peaks = np.array([paths[episode == e].max() for e in np.unique(episode)])
        self.h = float(np.quantile(peaks, 1.0 - self.alpha, method="higher"))
        return self

    def alarms(self, scores: np.ndarray, episode: np.ndarray, t: np.ndarray) -> dict[int, int]:
        return first_alarms(cusum_paths(scores, episode, t, self.k), episode, t, self.h)

    def state(self) -> dict:
        return {"base": self.base, "k": self.k, "h": self.h, "drift_quantile": self.drift_quantile, "alpha": self.alpha}


def sequential_metrics(alarms: dict[int, int], y: np.ndarray, episode: np.ndarray, t: np.ndarray,
                       clean_alarms: dict[int, int], clean_episodes: int) -> dict:
    """Attacked episodes alarmed at or after their first override, their delays, false alarms, clean rate."""
    detected, delays, early = 0, [], 0
    attacked = 0
    for e in np.unique(episode):
        rows = episode == e
        if not y[rows].any():
            continue
        attacked += 1
        first = int(t[rows][y[rows]].min())
        step = alarms.get(int(e))
        if step is None:
            continue
        if step < first:
            early += 1
        else:
            detected += 1
            delays.append(step - first)
    return {"episodes": attacked, "detected": detected / attacked if attacked else float("nan"),
            "false_alarms": early / attacked if attacked else float("nan"),
            "median_delay": float(np.median(delays)) if delays else float("nan"),
            "clean_flagged": len(clean_alarms) / clean_episodes if clean_episodes else float("nan")}
