"""An episode-level sequential detector: CUSUM over a per-step score (as Kazari et al. 2025).

Each step's score s_t (of any model) is first turned into its clean-tail surprisal

    z_t = -log(1 - F(s_t)),   F the empirical CDF of clean validation step scores (z capped at -log 1e-4),

so that any model's scores are on one scale (z ~ Exp(1) on clean steps), and then, per episode,

    S_{-1} = 0,   S_t = max(0, S_{t-1} + z_t - k),   alarm at the first t with S_t > h,

one alarm per episode, as early as the evidence allows. ``k`` (the drift allowance) is the
``drift_quantile`` of clean validation z, so normal steps pull S back to 0; ``h`` is calibrated on clean
validation *episodes*: the (1 - alpha) quantile of max_t S_t, so at most ``alpha`` of clean episodes ever
alarm. :meth:`Cusum.choose_drift` picks the drift quantile that detects most held-out attacked training
episodes (never test data).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

logger = logging.getLogger(__name__)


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


def crossings(seq, z, episode: np.ndarray, t: np.ndarray) -> list[tuple[int, float, object]]:
    """(row, statistic value, state) of each episode's first crossing of ``seq.h``, in episode order: ``seq``
    advanced row by row over ``z`` (its surprisal of the base scores; rows in any order, each episode's steps
    taken in t order) with its own ``start`` / ``advance`` / ``value``, the code the live service runs
    (detector/live/alarms.py), stopping at an episode's alarm."""
    out = []
    order = np.lexsort((t, episode)).tolist()
    state, last, done = None, None, False
    for row in order:
        e = episode[row]
        if e != last:
            state, last, done = seq.start(), e, False
        if done:
            continue
        state = seq.advance(state, z[row])
        value = seq.value(state)
        if value > seq.h:
            out.append((row, value, state))
            done = True
    return out


STATISTIC = "cusum"
"""The statistic's name in alarm records (streams.records.Alarm)."""
LEVELS = np.linspace(0.0, 1.0, 401)
DRIFT_GRID = (0.9, 0.95, 0.98, 0.99, 0.995)
DRIFT_GRID_AGENT = (0.9, 0.95, 0.98, 0.99, 0.995, 0.999)
"""The per-agent CUSUM's drift quantiles (agent_sequential.py): up to 0.999, where it is nearly a one-step test."""
Z_CAP = -np.log(1e-4)


@dataclass
class Cusum:
    """CUSUM with drift ``k`` and threshold ``h`` over the clean-tail surprisal of model ``base``'s scores."""

    base: str
    k: float = 0.0
    h: float = 0.0
    drift_quantile: float = 0.99
    alpha: float = 0.01
    reference: list | None = None  # clean validation score quantiles at LEVELS (F above)

    kind: ClassVar[str] = "cusum"
    statistic: ClassVar[str] = STATISTIC
    per_agent: ClassVar[bool] = False  # runs over the base model's per-window score

    # -- the statistic, one step at a time (live and offline share these: ``crossings``) ----------------
    @staticmethod
    def start() -> float:
        return 0.0

    def advance(self, state: float, z) -> float:
        return max(0.0, state + float(z) - self.k)

    @staticmethod
    def value(state: float) -> float:
        return state

    @staticmethod
    def crossing_agent(state: float) -> None:
        """None: a per-window statistic names nobody itself (the set's primary blames)."""
        return None

    def surprisal(self, scores: np.ndarray) -> np.ndarray:
        if self.reference is None:  # sets saved before the transform: raw scores
            return np.asarray(scores, np.float64)
        ref = np.asarray(self.reference)
        p = np.interp(scores, ref, np.linspace(0.0, 1.0, len(ref)))
        return np.minimum(-np.log(np.maximum(1.0 - p, 1e-12)), Z_CAP)

    def fit(self, scores: np.ndarray, episode: np.ndarray, t: np.ndarray) -> Cusum:
        """Calibrates F, k and h on clean validation rows."""
        self.reference = np.quantile(scores, LEVELS).tolist()
        z = self.surprisal(scores)
        self.k = float(np.quantile(z, self.drift_quantile))
        paths = cusum_paths(z, episode, t, self.k)
        peaks = np.array([paths[episode == e].max() for e in np.unique(episode)])
        self.h = float(np.quantile(peaks, 1.0 - self.alpha, method="higher"))
        return self

    def choose_drift(self, clean: tuple, attacked: tuple, grid=DRIFT_GRID) -> Cusum:
        """Refits with each drift quantile of ``grid`` on ``clean`` = (scores, episode, t) validation rows and
        keeps the one detecting most ``attacked`` = (scores, episode, t, y) episodes at or after their first
        override (ties: the earlier median alarm)."""
        return choose_drift(self, clean, attacked, grid)

    def alarms(self, scores: np.ndarray, episode: np.ndarray, t: np.ndarray) -> dict[int, int]:
        return first_alarms(cusum_paths(self.surprisal(scores), episode, t, self.k), episode, t, self.h)

    def state(self) -> dict:
        return {"base": self.base, "k": self.k, "h": self.h, "drift_quantile": self.drift_quantile, "alpha": self.alpha,
                "reference": self.reference}


def sequential_metrics(alarms: dict[int, int], y: np.ndarray, episode: np.ndarray, t: np.ndarray,
                       clean_alarms: dict[int, int], clean_episodes: int) -> dict:
    """Attacked episodes alarmed at or after their first override (share and count), their delays t_alarm -
    t_first_override, false alarms (an alarm before the first override: share and count), clean rate."""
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
            "false_alarms": early / attacked if attacked else float("nan"), "detected_n": detected,
            "false_alarm_n": early,
            "median_delay": float(np.median(delays)) if delays else float("nan"),
            "clean_flagged": len(clean_alarms) / clean_episodes if clean_episodes else float("nan")}


def choose_drift(detector, clean: tuple, attacked: tuple, grid):
    """``detector`` (a Cusum or an AgentCusum: ``drift_quantile``, ``fit``, ``alarms``) refitted on ``clean``
    with the drift quantile of ``grid`` that detects most ``attacked`` episodes (ties: the earlier median
    alarm); each try logged."""
    return choose(detector, clean, attacked, [{"drift_quantile": q} for q in grid])


def choose(detector, clean: tuple, attacked: tuple, candidates: list[dict], max_delay: float | None = None):
    """``detector`` refitted on ``clean`` with the attributes of the candidate that detects most ``attacked``
    episodes at or after their first override, among those whose median delay is <= ``max_delay`` (None: any;
    when none qualifies, all compete) in every group (``attacked``'s optional fifth array, a group per row,
    e.g. the dataset it came from: each attack's median, not only the pooled one); ties: the earlier
    (largest group) median alarm. Each try logged."""
    c, episode, t, y = attacked[:4]
    groups = attacked[4] if len(attacked) > 4 else np.zeros(len(t), np.int64)
    tried = []
    for cand in candidates:
        for name, value in cand.items():
            setattr(detector, name, value)
        detector.fit(*clean)
        alarms = detector.alarms(c, episode, t)
        m = sequential_metrics(alarms, y, episode, t, {}, 0)
        delays = [sequential_metrics(alarms, y[g], episode[g], t[g], {}, 0)["median_delay"]
                  for g in (groups == k for k in np.unique(groups))]
        delay = max(float(np.nan_to_num(d, nan=1e9)) for d in delays)
        tried.append(((max_delay is None or delay <= max_delay, m["detected"], -delay), cand))
        logger.info("%s: k %.3f, h %.3f, detected %.4f, median delay %s (largest of a group %s)", cand, detector.k,
                    detector.h, m["detected"], m["median_delay"], delay)
    if not any(key[0] for key, _ in tried):
        tried = [((True, *key[1:]), cand) for key, cand in tried]
    best = max(tried, key=lambda item: item[0])[1]
    for name, value in best.items():
        setattr(detector, name, value)
    return detector.fit(*clean)
