"""Episode alarms without a router: the live statistic equals the offline one row for row, however the steps
are cut into micro-batches; the status line counts alarms; readers that are not detectors leave alarms alone.
(With a real router, live alarms equal `marlguard score`'s: tests/test_live.py.)"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from marlguard.detector.live.alarms import EpisodeAlarms
from marlguard.detector.live.stats import LiveStats
from marlguard.detector.models.sequential import Cusum
from marlguard.detector.offline.alarms import alarm_rows, alarms_table
from marlguard.streams.records import NO_AGENT, Alarm

EPISODES, STEPS = 40, 25


def _rows(seed: int, shift: float):
    """Per-step scores of EPISODES x STEPS rows (episode-major); the second half of the episodes drift up."""
    rng = np.random.default_rng(seed)
    episode, t = np.repeat(np.arange(EPISODES), STEPS), np.tile(np.arange(STEPS), EPISODES)
    scores = rng.normal(size=len(t)) + shift * (episode >= EPISODES // 2) * (t >= 10)
    return scores, episode, t


def _models():
    cusum = Cusum("m", alpha=0.05, drift_quantile=0.9).fit(*_rows(1, 0.0))
    return SimpleNamespace(sequential=cusum, id="set-1")


def test_live_alarms_equal_offline_ones_whatever_the_micro_batches():
    ms = _models()
    scores, episode, t = _rows(2, 2.0)
    rows, values = alarm_rows(SimpleNamespace(episode=episode, t=t), {"m": scores}, ms)
    assert 0 < len(rows) < EPISODES
    rng = np.random.default_rng(3)
    live = EpisodeAlarms(ms)
    episodes = [SimpleNamespace(cusum=0.0, alarm=None) for _ in range(EPISODES)]
    order = np.argsort(t * EPISODES + rng.permutation(EPISODES)[episode], kind="stable")  # rounds, mixed episodes
    raised = []
    for part in np.array_split(order, 37):  # micro-batches of any size, an episode's steps in t order
        batch = [(episodes[episode[k]], SimpleNamespace(run="r", episode=int(episode[k]), t=int(t[k]))) for k in part]
        blamed = episode[part] % 3
        raised += live.update(batch, {"m": scores[part]}, blamed)
    assert live.raised == len(raised) == len(rows)
    by_episode = {a.episode: a for a in raised}
    for row, value in zip(rows.tolist(), values.tolist(), strict=True):
        a = by_episode[int(episode[row])]
        assert (a.t, a.value, a.threshold, a.attributed) == (t[row], value, ms.sequential.h, episode[row] % 3)
        assert (a.model, a.statistic, a.model_set) == ("m", "cusum", "set-1") and a.value > a.threshold


def test_a_set_without_a_sequential_detector_raises_no_alarm():
    live = EpisodeAlarms(SimpleNamespace(sequential=None, id="x"))
    ep = SimpleNamespace(cusum=0.0, alarm=None)
    assert not live.active and live.update([(ep, SimpleNamespace(run="r", episode=0, t=0))], {}, None) == []


def test_the_status_line_counts_alarmed_episodes():
    stats = LiveStats(with_truth=False)
    stats.alarmed_episodes = 3
    assert "| 3 alarmed |" in stats.line(0, {}, 0, 0)


def test_alarms_as_a_table_and_left_alone_by_a_tap(tmp_path):
    from marlguard.streams.datasets.tap import Tap

    alarm = Alarm("r", 4, 7, "m", "cusum", 3.5, 2.0, NO_AGENT, "set-1", 123)
    table = alarms_table([alarm]).to_pylist()
    assert table == [{"run": "r", "episode": 4, "t": 7, "model": "m", "statistic": "cusum", "value": 3.5,
                      "threshold": 2.0, "attributed": -1, "model_set": "set-1"}]
    tap = Tap(tmp_path / "ds", "spread", with_truth=True)
    tap.add(alarm)
    assert tap.report.ignored["alarm"] == 1 and not tap.report.rejects
    tap.abort()
