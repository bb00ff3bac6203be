"""CUSUM: one alarm per episode, calibrated on clean episodes."""

from __future__ import annotations

import numpy as np

from marlguard.detector.models.sequential import Cusum, cusum_paths, sequential_metrics


def test_cusum_recursion_on_a_hand_case():
    scores = np.array([0.0, 2.0, 2.0, 0.0, 3.0])
    paths = cusum_paths(scores, np.zeros(5, int), np.arange(5), k=1.0)
    assert paths.tolist() == [0.0, 1.0, 2.0, 1.0, 3.0]


def test_calibration_bounds_clean_alarms_and_catches_a_shift():
    rng = np.random.default_rng(0)
    n, T = 400, 25
    episode, t = np.repeat(np.arange(n), T), np.tile(np.arange(T), n)
    clean = rng.exponential(1.0, n * T)
    det = Cusum("predictive_lstm", alpha=0.01).fit(clean, episode, t)
    fresh = rng.exponential(1.0, n * T)
    clean_alarms = det.alarms(fresh, episode, t)
    assert len(clean_alarms) / n <= 0.03
    attacked = rng.exponential(1.0, n * T)
    y = (t >= 5) & (rng.random(n * T) < 0.25)
    attacked[y] += 8.0
    m = sequential_metrics(det.alarms(attacked, episode, t), y, episode, t, clean_alarms, n)
    assert m["detected"] > 0.95 and m["median_delay"] <= 3 and m["false_alarms"] < 0.05
