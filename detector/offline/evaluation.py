"""Detection metrics (ARCHITECTURE.md, "Definitions"), computed per step and per episode.

Within attacked episodes a step is positive when the compromised agent's action was overridden at t;
the non-overridden steps of those episodes are negatives (the paper's Table 3 counts them so). Clean
episodes are scored separately (their false-positive rate) and pooled in alongside. At a 100 % attack rate
every step is positive, so precision is trivially 100 % there.

Episodes (issue 14, "Definitions"). With t0 = the episode's first overridden step:

    detected by flags    a flag at an overridden step (a flag on a normal step after t0 is not a detection)
    delay                t(first flagged overridden step) - t0   (0 = flagged at the first override)
    false alarm          a flag at t < t0 (counted separately; the episode may still be detected later)

Rates over episodes are binomial proportions and get Wilson score intervals (:func:`wilson`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from sklearn.metrics import average_precision_score, roc_auc_score

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


@dataclass
class DetectionMetrics:
    steps: int
    positives: int
    precision: float
    recall: float
    fpr_attacked: float  # false positives / negatives, non-overridden steps of attacked episodes
    fpr_clean: float  # flagged steps of clean episodes / their steps
    auroc: float  # within attacked episodes
    auprc: float
    auroc_pooled: float  # attacked + clean episodes
    episode_detection: float  # attacked episodes with a flag at an overridden step
    false_alarm_episodes: float  # attacked episodes flagged before their first override
    median_delay: float  # t(first flagged overridden step) - t(first override), over detected episodes
    mean_delay: float
    realised_rate: float  # overridden steps / steps (cells are labelled by the requested rate)
    episodes: int = 0  # attacked episodes
    detected_episodes: int = 0
    false_alarm_count: int = 0  # attacked episodes with a flag before their first override

    def row(self) -> dict:
        return asdict(self)


def _safe(fn, y, s) -> float:
    return float(fn(y, s)) if 0 < y.sum() < len(y) else float("nan")


def wilson(successes: int, n: int) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion at 95 %: (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2))
    / (1 + z^2/n); (nan, nan) for n = 0."""
    if n == 0:
        return float("nan"), float("nan")
    p, z2 = successes / n, Z95 * Z95
    centre, half = p + z2 / (2 * n), Z95 * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return float((centre - half) / (1 + z2 / n)), float((centre + half) / (1 + z2 / n))


def episode_delays(flags, y, episode, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per attacked episode (episodes without an override are skipped): (detected, delay of each detected
    one, false alarm) of the module docstring."""
    flags, y, episode, t = (np.asarray(a) for a in (flags, y, episode, t))
    detected, delays, alarms = [], [], []
    order = np.lexsort((t, episode))
    cuts = np.flatnonzero(np.diff(episode[order])) + 1
    for rows in np.split(order, cuts) if len(order) else []:
        yy, f, tt = y[rows].astype(bool), flags[rows].astype(bool), t[rows]
        if not yy.any():
            continue
        t0 = tt[yy].min()
        alarms.append(bool((f & (tt < t0)).any()))
        hits = tt[f & yy]
        detected.append(len(hits) > 0)
        if len(hits):
            delays.append(int(hits.min() - t0))
    return np.array(detected, bool), np.array(delays, float), np.array(alarms, bool)


def detection_metrics(scores, flags, y, episode, t, clean_scores=None, clean_flags=None) -> DetectionMetrics:
    """Metrics of one attack x setting x rate cell: rows of attacked episodes, plus clean episodes' rows."""
    scores, flags, y = np.asarray(scores, float), np.asarray(flags, bool), np.asarray(y, bool)
    tp, fp = int((flags & y).sum()), int((flags & ~y).sum())
    pos, neg = int(y.sum()), int((~y).sum())
    clean_scores = np.zeros(0) if clean_scores is None else np.asarray(clean_scores, float)
    clean_flags = np.zeros(0, bool) if clean_flags is None else np.asarray(clean_flags, bool)
    pooled_y = np.concatenate([y, np.zeros(len(clean_scores), bool)])
    pooled_s = np.concatenate([scores, clean_scores])
    detected, delays, alarms = episode_delays(flags, y, np.asarray(episode), np.asarray(t))
    return DetectionMetrics(
        steps=len(y), positives=pos,
        precision=tp / (tp + fp) if tp + fp else float("nan"),
        recall=tp / pos if pos else float("nan"),
        fpr_attacked=fp / neg if neg else float("nan"),
        fpr_clean=float(clean_flags.mean()) if len(clean_flags) else float("nan"),
        auroc=_safe(roc_auc_score, y, scores), auprc=_safe(average_precision_score, y, scores),
        auroc_pooled=_safe(roc_auc_score, pooled_y, pooled_s),
        episode_detection=float(detected.mean()) if len(detected) else float("nan"),
        false_alarm_episodes=float(alarms.mean()) if len(alarms) else float("nan"),
        median_delay=float(np.median(delays)) if len(delays) else float("nan"),
        mean_delay=float(delays.mean()) if len(delays) else float("nan"),
        realised_rate=pos / len(y) if len(y) else float("nan"),
        episodes=len(detected), detected_episodes=int(detected.sum()), false_alarm_count=int(alarms.sum()),
    )
