"""Detection metrics on hand-made cases."""

from __future__ import annotations

import math

import numpy as np

from marlguard.detector.offline.evaluation import detection_metrics


def test_precision_recall_delay_and_false_alarms():
    # two attacked episodes of 5 steps: episode 0 overridden at t=2,3; episode 1 at t=1
    episode = np.repeat([0, 1], 5)
    t = np.tile(np.arange(5), 2)
    y = np.array([0, 0, 1, 1, 0, 0, 1, 0, 0, 0], bool)
    flags = np.array([0, 0, 0, 1, 1, 1, 0, 0, 0, 0], bool)  # ep 0: detected 1 step late; ep 1: alarm at t=0
    scores = flags.astype(float) + 0.1 * y
    m = detection_metrics(scores, flags, y, episode, t, clean_scores=np.zeros(10), clean_flags=np.r_[1, np.zeros(9)])
    assert m.precision == 1 / 3 and m.recall == 1 / 3
    assert m.fpr_attacked == 2 / 7 and m.fpr_clean == 0.1
    assert m.episode_detection == 0.5 and m.false_alarm_episodes == 0.5
    assert m.median_delay == 1.0
    assert 0.5 < m.auroc < 1.0


def test_undefined_cells_are_nan_not_errors():
    m = detection_metrics(np.zeros(4), np.zeros(4, bool), np.ones(4, bool), np.zeros(4), np.arange(4))
    assert m.recall == 0.0 and math.isnan(m.precision) and math.isnan(m.auroc)
