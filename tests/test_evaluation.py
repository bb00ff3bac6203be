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


def test_a_flag_on_a_normal_step_after_the_first_override_is_no_detection():
    # one attacked episode, overridden at t=1 only; flagged at t=3 (a normal step): not detected
    y, flags = np.array([0, 1, 0, 0, 0], bool), np.array([0, 0, 0, 1, 0], bool)
    m = detection_metrics(flags.astype(float), flags, y, np.zeros(5, int), np.arange(5))
    assert m.episode_detection == 0.0 and m.detected_episodes == 0 and math.isnan(m.median_delay)
    assert m.false_alarm_count == 0 and m.realised_rate == 0.2
    # flagged at the override itself: detected, delay 0 (t_alarm - t_first_override)
    m = detection_metrics(y.astype(float), y, y, np.zeros(5, int), np.arange(5))
    assert m.episode_detection == 1.0 and m.median_delay == 0.0


def test_a_tie_blames_nobody_and_the_adversary_is_never_blamed():
    from marlguard.detector.models.blame import blame
    from marlguard.streams.records import NO_AGENT

    # deception: agent 0 is the adversary, monitored agents 1 and 2; its surprise is the largest in row 0
    per_agent = np.array([[9.0, 1.0, 2.0], [0.0, 3.0, 3.0], [0.0, 4.0, 1.0]])
    good = [1, 2]
    assert blame(per_agent[:, good], good).tolist() == [2, NO_AGENT, 1]


def test_attribution_shares_ties_counts_only_from_the_first_override_and_needs_50():
    from marlguard.detector.offline.attribution import (
        MIN_ATTRIBUTED,
        alarm_attribution,
        episode_credit,
        flag_attribution,
    )

    assert episode_credit(np.array([0, 1]), 0) == 0.5  # a tie: shared, not given to agent 0
    assert episode_credit(np.array([1, 1, 0]), 0) == 0.0 and episode_credit(np.array([-1, -1]), 1) == 0.0
    n, T = MIN_ATTRIBUTED, 4
    episode, t = np.repeat(np.arange(n), T), np.tile(np.arange(T), n)
    y = t == 2  # first override at t=2
    compromised = np.ones(n * T, int)
    blamed = np.where(t < 2, 0, 1)  # blames agent 0 before the override, the compromised agent 1 after
    flags = np.ones(n * T, bool)
    got = flag_attribution(flags, blamed, y, compromised, episode, t)
    assert got == {"value": 1.0, "count": n}  # the flags before t=2 never count
    few = episode < n - 1
    assert flag_attribution(flags[few], blamed[few], y[few], compromised[few], episode[few], t[few])["value"] is None
    early = np.flatnonzero(t == 0)  # alarms before the first override: false alarms, not attributed
    assert alarm_attribution(early, blamed, y, compromised, episode, t)["count"] == 0
    late = np.flatnonzero(t == 3)
    assert alarm_attribution(late, blamed, y, compromised, episode, t) == {"value": 1.0, "count": n}
