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


def test_per_agent_live_alarms_equal_offline_ones_and_blame_the_crossing_agent():
    """The per-agent CUSUM (one statistic per monitored agent, detector/models/agent_sequential.py): the same
    alarms live and offline, each blaming the agent whose statistic crossed, not the primary's agent."""
    from marlguard.detector.models.agent_sequential import AgentCusum
    from marlguard.detector.modelsets.model_set import Scores
    from marlguard.detector.offline.alarms import alarm_crossings

    agents = [1, 2]
    rng = np.random.default_rng(5)
    episode, t = np.repeat(np.arange(EPISODES), STEPS), np.tile(np.arange(STEPS), EPISODES)
    clean = rng.exponential(1.0, (len(t), 2))
    seq = AgentCusum("m", agents=agents, alpha=0.05, drift_quantile=0.95).fit(clean, episode, t)
    c = rng.exponential(1.0, (len(t), 2))
    hit = (episode >= EPISODES // 2) & (t >= 10)
    c[hit, episode[hit] % 2] += 2.5  # even episodes: agent 1 drifts, odd ones: agent 2
    scores = Scores({"m": c.max(axis=1)})
    scores.agents = c
    ms = SimpleNamespace(sequential=seq, id="set-2")
    rows, values, crossed = alarm_crossings(SimpleNamespace(episode=episode, t=t), scores, ms)
    assert 0 < len(rows) < EPISODES
    live = EpisodeAlarms(ms)
    episodes = [SimpleNamespace(cusum=None, alarm=None) for _ in range(EPISODES)]
    order = np.argsort(t * EPISODES + rng.permutation(EPISODES)[episode], kind="stable")
    raised = []
    for part in np.array_split(order, 29):
        batch = [(episodes[episode[k]], SimpleNamespace(run="r", episode=int(episode[k]), t=int(t[k]))) for k in part]
        part_scores = Scores({"m": scores["m"][part]})
        part_scores.agents = c[part]
        raised += live.update(batch, part_scores, np.full(len(part), 9))  # the primary's agent: never used
    by_episode = {a.episode: a for a in raised}
    assert len(by_episode) == len(raised) == len(rows)
    for row, value, agent in zip(rows.tolist(), values.tolist(), crossed.tolist(), strict=True):
        a = by_episode[int(episode[row])]
        assert (a.t, a.value, a.threshold, a.attributed, a.statistic) == (t[row], value, seq.h, agent, "agent_cusum")
    late = [a for a in raised if a.episode >= EPISODES // 2 and a.t >= 10]
    assert late and all(a.attributed == agents[a.episode % 2] for a in late)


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
