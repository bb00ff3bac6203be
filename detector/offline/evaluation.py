"""Detection metrics (ARCHITECTURE.md, "Definitions"), computed per step and per episode.

Within attacked episodes a step is positive when the compromised agent's action was overridden at t;
the non-overridden steps of those episodes are negatives (the paper's Table 3 counts them so). Clean
episodes are scored separately (their false-positive rate) and pooled in alongside. At a 100 % attack rate
every step is positive, so precision is trivially 100 % there.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from sklearn.metrics import average_precision_score, roc_auc_score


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
    episode_detection: float  # attacked episodes flagged at or after their first override
    false_alarm_episodes: float  # attacked episodes flagged before their first override
    median_delay: float  # steps from first override to first flag, over detected episodes
    mean_delay: float

    def row(self) -> dict:
        return asdict(self)


def _safe(fn, y, s) -> float:
    return float(fn(y, s)) if 0 < y.sum() < len(y) else float("nan")


def episode_delays(flags, y, episode, t) -> tuple[np.ndarray, np.ndarray]:
    """Per attacked episode: (detected, delay); a flag before the first override counts as a false alarm."""
    detected, delays, alarms = [], [], []
    for e in np.unique(episode):
        rows = episode == e
        order = np.argsort(t[rows])
        f, yy = flags[rows][order], y[rows][order]
        if not yy.any():
            continue
        first = int(np.argmax(yy))
        alarms.append(bool(f[:first].any()))
        hits = np.flatnonzero(f[first:])
        detected.append(len(hits) > 0)
        if len(hits):
            delays.append(int(hits[0]))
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
    )
