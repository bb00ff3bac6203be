"""The live path with real processes: router, generator and detector(s), shipped team and model set."""

from __future__ import annotations

import subprocess
from collections import Counter

import numpy as np
import pyarrow.parquet as pq
import pytest

from marlguard.detector.modelsets.model_set import fast_lane_names, load_model_set
from marlguard.detector.recording.inspect import read_recording
from marlguard.detector.recording.recorder import recording_name
from marlguard.streams.records import Alarm, Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from tests.conftest import marlguard, stop


def start_detector(router, *extra):
    """A `marlguard detect` child, ready. Fast lane only unless ``extra`` names ``--lanes``: these tests judge
    verdicts, and loading and scoring the set's other models is most of a detector's cost (the full lane has
    its own tests, test_lanes.py)."""
    lanes = () if "--lanes" in extra else ("--lanes", "fast")
    proc = subprocess.Popen(marlguard("detect", "--connect", router, "--env", "spread", "--status-every", "60",
                                      *lanes, *extra),
                            stderr=subprocess.PIPE, text=True)
    lines = [proc.stderr.readline()]  # with --rerun-dir the recorder's lines come first, in either order
    while lines[-1] and not ("marlguard detect:" in lines[-1] and "ready" in lines[-1]):
        lines.append(proc.stderr.readline())
    assert lines[-1], "".join(lines)  # the detector ended before it was ready
    return proc


def generate(router, out, episodes=30, shards=1, rate=0.5):
    res = subprocess.run(marlguard("generate", "--connect", router, "--env", "spread", "--episodes", str(episodes),
                                   "--attack", "random", "--rate", str(rate), "--seed-range", "detector_test",
                                   "--shards", str(shards), "--batch", "16", "--wait-detectors", "30",
                                   "--out", str(out)), capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr


def collect_verdicts(sub, expected):
    verdicts = []
    while len(verdicts) < expected:
        got = sub.get(timeout_s=20.0)
        assert got is not None, f"{len(verdicts)} of {expected} verdicts arrived"
        verdicts.append(got.record)
    extra = sub.get(timeout_s=1.0)
    assert extra is None, f"an extra verdict arrived: {extra.record}"
    return verdicts


@pytest.fixture
def verdict_sub(router):
    with session(SessionSettings(connect=[router])) as sess, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "verdict")], "test", "t") as sub:
        yield sub


def drain(sub) -> list:
    """Every record ``sub`` holds or receives until a second passes without one."""
    out = []
    while (got := sub.get(timeout_s=1.0)) is not None:
        out.append(got.record)
    return out


def test_streaming_verdicts_equal_offline_scores_and_recordings_read_back(router, verdict_sub, tmp_path):
    rrd = tmp_path / "rrd"
    det = start_detector(router, "--truth", "--rerun-dir", str(rrd))
    try:
        with session(SessionSettings(connect=[router])) as sess, \
                RecordSubscriber(sess, [keys.env_keyexpr("spread", "alarm")], "test", "a") as alarm_sub:
            generate(router, tmp_path / "run.parquet")
            verdicts = collect_verdicts(verdict_sub, 30 * 25)
            alarms = drain(alarm_sub)
    finally:
        assert stop(det) == 0
    assert all(isinstance(v, Verdict) for v in verdicts)
    counts = Counter((v.run, v.episode, v.t) for v in verdicts)
    assert len(counts) == 30 * 25 and set(counts.values()) == {1} and all(v.gap == 0 for v in verdicts)
    fast = fast_lane_names(_shipped())  # the verdicts' models; the full lane's: tests/test_lanes.py
    res = subprocess.run(marlguard("score", str(tmp_path / "run.parquet"), "--out", str(tmp_path / "s.parquet"),
                                   "--alarms", str(tmp_path / "a.parquet"), "--models", str(_shipped()),
                                   "--only", ",".join(fast)),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    offline = pq.read_table(tmp_path / "s.parquet").to_pydict()
    live = {(v.run, v.episode, v.t): v for v in verdicts}
    assert all(set(v.scores) == set(fast) for v in verdicts)
    for k, key in enumerate(zip(offline["run"], offline["episode"], offline["t"], strict=True)):
        v = live[key]
        for name in fast:
            assert abs(v.scores[name] - offline[f"score_{name}"][k]) <= 1e-6
        assert v.flag == offline["flag"][k]
    alarmed = assert_live_alarms_equal_offline(alarms, pq.read_table(tmp_path / "a.parquet").to_pylist())
    assert {a.statistic for a in alarms} == {"agent_cusum"}  # the shipped set's per-agent CUSUM, blaming its crosser
    files = sorted(rrd.glob("*.rrd"))
    assert alarmed and {f.name for f in files} == {recording_name(*key) for key in alarmed}  # alarmed by default
    summary = read_recording(files[0])
    for entity in ("/map/agents", "/map/landmarks", f"/scores/{fast[0]}", f"/scores/{fast[0]}/threshold", "/log",
                   "/actions/agent_0", "/episode", "/map/trails/agent_0"):
        assert entity in summary.entities
    assert summary.first_flag is not None and "compromised (truth) agent: 0" in summary.summary
    props = summary.properties  # the structured twin of the summary document
    assert props.compromised == 0 and props.flagged_steps[0] == summary.first_flag and props.steps == summary.steps
    assert len({read_recording(f).recording_id for f in files}) == len(files)  # never merged in the viewer
    res = subprocess.run(marlguard("inspect", str(rrd)), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.count(".rrd:") == len(files)


def assert_live_alarms_equal_offline(live: list, offline: list[dict]) -> set[tuple[str, int]]:
    """The detector's alarms are `score`'s: one per alarmed episode, the same step, statistic (to the 1e-6 of
    the scores), threshold, blamed agent and model set; returns the alarmed episodes."""
    assert all(isinstance(a, Alarm) for a in live)
    by_episode = {(a.run, a.episode): a for a in live}
    assert len(by_episode) == len(live), "an episode alarmed twice"
    assert set(by_episode) == {(o["run"], o["episode"]) for o in offline}
    for o in offline:
        a = by_episode[o["run"], o["episode"]]
        assert (a.t, a.model, a.statistic, a.threshold, a.attributed, a.model_set) == \
            (o["t"], o["model"], o["statistic"], o["threshold"], o["attributed"], o["model_set"])
        assert abs(a.value - o["value"]) <= 1e-4 and a.value > a.threshold and a.time_ns > 0
    return set(by_episode)


def test_two_workers_give_exactly_one_verdict_per_step(router, verdict_sub, tmp_path):
    workers = [start_detector(router, "--worker", f"{i}/2", "--shards", "4") for i in range(2)]
    try:
        generate(router, tmp_path / "run.parquet", episodes=24, shards=4)
        verdicts = collect_verdicts(verdict_sub, 24 * 25)
    finally:
        for w in workers:
            assert stop(w) == 0
    counts = Counter((v.run, v.episode, v.t) for v in verdicts)
    assert len(counts) == 24 * 25 and set(counts.values()) == {1}
    assert len({v.episode % 4 for v in verdicts}) == 4


def _shipped():
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION

    return shipped_model_set_dir("spread", DEFAULT_EXECUTION)


def test_verdict_scores_are_finite_and_named(router, verdict_sub, tmp_path):
    det = start_detector(router)
    try:
        generate(router, tmp_path / "r.parquet", episodes=4, rate=0.0)
        verdicts = collect_verdicts(verdict_sub, 4 * 25)
    finally:
        stop(det)
    primary = load_model_set(_shipped()).primary
    assert all(np.isfinite(list(v.scores.values())).all() and primary in v.scores for v in verdicts)


def test_a_begin_is_judged_by_its_execution_mode(router):
    """A begin of another mode than the model set's is rejected ``execution_mismatch``; a version-1 begin (no
    mode) is read as soft, and where the set is sampled rejected ``execution_unknown``; their episodes' later
    records are ``no_begin``. Every reject is counted."""
    import dataclasses

    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.streams.transport.subscribe import Received
    from marlguard.tools.lab.synthetic import synthetic_episode

    ms = load_model_set(shipped_model_set_dir("spread", "soft"))
    assert ms.execution == "soft"
    begin, pairs, _ = synthetic_episode("spread", "modes", 0, seed=1, steps=2)

    def got(rec):
        return Received(rec, "marlguard/v1/spread/0/modes/x", None, 0)

    with session(SessionSettings(connect=[router])) as sess:
        svc = DetectorService(sess, ms, ServiceConfig(env="spread"))
        try:
            svc.handle(got(dataclasses.replace(begin, execution="sampled")))
            svc.handle(got(pairs[0][0]))
            svc.handle(got(dataclasses.replace(begin, episode=1, execution=None)))  # version 1: soft
            ms.info = {**ms.info, "execution": "sampled"}
            svc.handle(got(dataclasses.replace(begin, episode=2, execution=None)))
            svc.handle(got(dataclasses.replace(begin, episode=3, execution="sampled")))
            rejects = dict(svc.sub.rejects)
            assert rejects == {"execution_mismatch": 1, "no_begin": 1, "execution_unknown": 1}, rejects
            assert set(svc.tracker.open) == {("modes", 1), ("modes", 3)}
        finally:
            svc.close()
