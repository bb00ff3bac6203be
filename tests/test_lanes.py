"""The live detector's two lanes, with a real router, a real generator and a small set fitted here.

The set holds three models: random_forest (primary), knn (its sequential statistic's model) and online_linear;
the fast lane is the first two, in every verdict; the full lane online_linear, in scores records.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from marlguard.detector.live.full_lane import default_lanes, lanes_of
from marlguard.streams.codec.frame import encode
from marlguard.streams.codec.scores import split_scores
from marlguard.streams.records import Scores, Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber

MODELS = ("random_forest", "knn", "online_linear")


@pytest.fixture(scope="module")
def three_models(tmp_path_factory):
    """A set of three cheap models fitted on a few episodes (seed range demo: never test data)."""
    from marlguard.detector.modelsets.training import FitConfig, fit_model_set
    from marlguard.streams.datasets.dataset import read_dataset
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    folder = tmp_path_factory.mktemp("lanes")
    paths = []
    for name, attack, rate in (("clean", "none", 0.0), ("attacked", "random", 0.5)):
        paths.append(folder / name)
        generate_dataset(GenerateConfig(episodes=10, attack=attack, rate=rate, out=paths[-1],
                                        seed=3000 if rate else 2000))
    cfg = FitConfig(models=MODELS, primary="random_forest", sequential_base="knn")
    return fit_model_set([read_dataset(p) for p in paths], None, cfg).save(folder / "set")


def test_the_fast_lane_is_the_primary_and_the_sequential_base(three_models):
    from marlguard.detector.modelsets.model_set import load_model_set

    ms = load_model_set(three_models)
    assert lanes_of(ms) == (["random_forest", "knn"], ["online_linear"]) and default_lanes(ms) == "full"
    alone = load_model_set(three_models, ["random_forest"])
    assert lanes_of(alone) == (["random_forest"], []) and default_lanes(alone) == "fast"


def test_detect_with_the_fast_lane_only_loads_just_its_models(three_models):
    """`detect --lanes fast` loads the fast lane named by the manifest, nothing else, and scores as the whole
    set's fast lane does."""
    from marlguard.detector.modelsets.model_set import fast_lane_names, load_model_set
    from marlguard.tools.cli import build_parser
    from marlguard.tools.commands.detect import load_models

    assert fast_lane_names(three_models) == lanes_of(load_model_set(three_models))[0]
    args = build_parser().parse_args(["detect", "--env", "spread", "--models", str(three_models), "--lanes", "fast",
                                      "--execution", load_model_set(three_models).execution])
    fast = load_models(args)
    assert list(fast.models) == ["random_forest", "knn"] and fast.sequential.base == "knn"
    whole = load_model_set(three_models)
    assert (fast.primary, fast.id, fast.sequential) == (whole.primary, whole.id, whole.sequential)


def test_a_block_is_split_into_records_under_the_limit_and_reads_back_whole():
    n = 5000
    rng = np.random.default_rng(0)
    scores = {"random_forest": rng.random(n), "knn": rng.random(n) * 9, "svm": -rng.random(n)}
    parts = split_scores("run-1", "ms", np.arange(n) // 25, np.arange(n) % 25, scores, 7, 60_000)
    frames = [encode(p) for p in parts]
    assert len(parts) > 1 and all(len(f) <= 60_000 for f in frames)
    assert sum(p.n_rows for p in parts) == n
    for name, values in scores.items():
        np.testing.assert_array_equal(np.concatenate([p.scores[name] for p in parts]), values)


def _collect(sub, want, timeout_s: float = 20.0) -> list:
    """Records from ``sub`` until ``want(records)`` holds; fails after ``timeout_s`` without a record."""
    out = []
    while not want(out):
        got = sub.get(timeout_s=timeout_s)
        assert got is not None, f"stalled after {len(out)} records"
        out.append(got.record)
    return out


def _live_run(router, models, out, episodes: int, rrd, full_lane: str = "thread") -> tuple[list, list, str]:
    """(verdicts, scores records, the final status line of the full lane's service) of a detector (in-process,
    its own thread and session) judging ``episodes`` episodes of a real generator run (in-process too, written
    to ``out``), with a recorder beside it (its own session and thread) writing every flagged episode to
    ``rrd``. ``full_lane`` "process": the full lane is a ScoreLaneService of its own (session and thread), as
    the `marlguard score-lane` process beside `detect` runs it."""
    import threading

    from marlguard.detector.live.score_lane import ScoreLaneService
    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.detector.recording.recorder import RecordingInfo
    from marlguard.detector.recording.service import RecorderConfig, RecorderService
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    steps, stop_now = episodes * 25, threading.Event()
    settings = SessionSettings(connect=[router])
    with session(settings) as sess, session(settings) as own, session(settings) as rec_sess, \
            session(settings) as lane_sess, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "verdict")], "test", "v") as vsub, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "scores")], "test", "s") as ssub:
        lane = None if full_lane == "thread" else ScoreLaneService(
            lane_sess, models, ServiceConfig(env="spread", status_every_s=60, instance="full-w0"))
        service = DetectorService(own, models, ServiceConfig(env="spread", status_every_s=60, full_lane=full_lane))
        recorder = RecorderService(rec_sess, RecordingInfo.of(models), RecorderConfig(
            folder=str(rrd), rule="flagged", full_lane=("online_linear",), status_every_s=60, per_minute=2))
        threads = [threading.Thread(target=service.run, args=(stop_now.is_set,)),
                   threading.Thread(target=recorder.run, args=(stop_now.is_set,))]
        threads += [] if lane is None else [threading.Thread(target=lane.run, args=(stop_now.is_set,))]
        for thread in threads:
            thread.start()
        try:
            generate_dataset(GenerateConfig(episodes=episodes, attack="random", rate=0.5, seed_range="detector_test",
                                            batch=3, out=out, publish=settings, wait_detectors=30))
            verdicts = _collect(vsub, lambda got: len(got) >= steps)
            blocks = _collect(ssub, lambda got: sum(b.n_rows for b in got) >= steps)
        finally:
            stop_now.set()
            for thread in threads:
                thread.join()
            service.close()
            if lane is not None:
                lane.close()
            recorder.close()
        assert vsub.get(timeout_s=0.3) is None and ssub.get(timeout_s=0.3) is None, "more than one a step"
        assert lane is None or service.full is None  # the lane's process scores it, the verdicts' does not
        return verdicts, blocks, (service if lane is None else lane).status_line()


@pytest.mark.parametrize("full_lane", ["thread", pytest.param("process", marks=pytest.mark.slow)])
def test_every_step_has_a_verdict_and_a_full_lane_score_equal_to_offline(router, three_models, tmp_path, full_lane):
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.offline.scoring import score_dataset
    from marlguard.streams.datasets.dataset import read_dataset

    ms = load_model_set(three_models)
    ms.models["random_forest"].threshold_ = -1.0  # every step flagged, so the recorder has episodes to record
    steps = 6 * 25
    verdicts, blocks, status = _live_run(router, ms, tmp_path / "run", 6, tmp_path / "rrd", full_lane)
    assert "full lane (1 models) lag 0 steps" in status and f"{steps} steps scored" in status
    assert all(isinstance(v, Verdict) and set(v.scores) == {"random_forest", "knn"} for v in verdicts)
    assert all(isinstance(b, Scores) and list(b.scores) == ["online_linear"] for b in blocks)
    live = {(v.run, v.episode, v.t): dict(v.scores) for v in verdicts}
    rows = Counter()
    for b in blocks:
        for k, (episode, t) in enumerate(zip(b.episode.tolist(), b.t.tolist(), strict=True)):
            rows[b.run, episode, t] += 1
            live[b.run, episode, t]["online_linear"] = float(b.scores["online_linear"][k])
    assert len(live) == steps and set(rows) == set(live) and set(rows.values()) == {1}
    ds = read_dataset(tmp_path / "run")
    offline = score_dataset(ds, ms)[0]
    for k, key in enumerate(zip(ds.column("run").tolist(), ds.column("episode").tolist(), ds.column("t").tolist(),
                                strict=True)):
        for name in MODELS:
            assert abs(live[key][name] - offline[name][k]) <= 1e-6, (key, name)
    _recordings_hold_the_full_lane(tmp_path / "rrd", live, ms)


def test_lanes_fast_scores_the_verdicts_models_only(router, three_models):
    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.tools.commands.detect import _lanes_text

    ms = load_model_set(three_models)
    with session(SessionSettings(connect=[router])) as sess:
        fast = DetectorService(sess, ms, ServiceConfig(env="spread", lanes="fast", instance="f"))
        both = DetectorService(sess, ms, ServiceConfig(env="spread", instance="b"))
        try:
            assert fast.full is None and "full lane" not in fast.status_line()
            assert list(fast.fast.models) == ["random_forest", "knn"]
            assert list(both.full.models) == ["online_linear"] and "full lane (1 models) lag 0" in both.status_line()
            assert _lanes_text(both) == "fast lane random_forest, knn; full lane online_linear"
            assert _lanes_text(fast) == "random_forest, knn"
        finally:
            fast.close()
            both.close()


def _recordings_hold_the_full_lane(rrd, live: dict, ms) -> None:
    """Every recording has one series per model, the full lane's included, whose highest point is the
    episode's highest live score of that model."""
    from marlguard.detector.recording.inspect import read_recording

    files = sorted(rrd.glob("*.rrd"))
    assert len(files) == 2, files  # the per-minute cap
    for path in files:
        summary = read_recording(path)
        run, episode = summary.properties.run, summary.properties.episode
        assert "/scores/online_linear" in summary.entities and set(summary.scores) == set(MODELS)
        for name in MODELS:
            top = max(s[name] for (r, e, _), s in live.items() if (r, e) == (run, episode))
            assert summary.scores[name] == (top, ms.models[name].threshold_)


def test_an_alarmed_episode_without_a_flagged_step_is_recorded(tmp_path):
    """With the sequential statistic on another model than the primary, an episode may alarm with no step
    flagged: its recording is written and reads back (no flag, no first flag)."""
    from marlguard.detector.recording.inspect import read_recording
    from marlguard.detector.recording.recorder import write_recording
    from tests.test_recording import INFO, flagged_episode

    ep, end = flagged_episode()
    ep.flagged_at, ep.blamed = [], []
    summary = read_recording(write_recording(tmp_path / "a.rrd", ep, end, INFO, 0))
    assert summary.first_flag is None and summary.flags == [] and summary.steps == 25
    assert summary.properties.flagged_steps == () and "flagged at 0 of 25 steps\n" in summary.summary


def test_a_failed_full_lane_says_so_and_counts_what_it_leaves_unscored():
    from marlguard.detector.live.full_lane import Block, FullLane

    class Broken:
        def score(self, x, mask):
            raise RuntimeError("no scores today")

    lane = FullLane({"broken": Broken()}, "ms", publisher_of=None)
    block = Block(np.zeros((3, 4, 2), np.float32), np.ones((3, 4), np.float32), ["r"] * 3, np.arange(3), np.zeros(3), [None] * 3)
    lane.submit(block)
    assert not lane.drain(5.0)  # the first block's steps stay counted in the lag
    lane.submit(block)
    lane.close(0.1)
    assert "FAILED: RuntimeError: no scores today; 3 steps since left unscored" in lane.line() and lane.lag == 3


def test_a_lagging_full_lane_scores_the_waiting_micro_batches_together_and_loses_none():
    import threading

    from marlguard.detector.live.full_lane import Block, FullLane
    from marlguard.streams.codec.message import decode_message

    gate, calls, sent = threading.Event(), [], []

    class Slow:  # the first call waits for the gate: the blocks behind it queue up
        def score(self, x, mask):
            calls.append(len(x))
            started.set()
            gate.wait(10)
            return x[:, 0, 0].astype(np.float64)

    class Publisher:  # what the lane needs of a RecordPublisher: shards and a put
        n_shards = 2

        def publish_bytes(self, episode, kind, payload):
            sent.extend(decode_message(payload))

    lane = FullLane({"slow": Slow()}, "ms", lambda run: Publisher(), max_rows=10)
    started = threading.Event()
    for k in range(4):  # 4 micro-batches of 3 steps: episodes 0..2 at steps 0..3
        x = np.full((3, 4, 2), k, np.float32) + np.arange(3, dtype=np.float32)[:, None, None] * 10
        lane.submit(Block(x, np.ones((3, 4), np.float32), ["r"] * 3, np.arange(3), np.full(3, k), [None] * 3))
        if k == 0:  # the lane is inside its first call before the others are queued
            assert started.wait(10)
    gate.set()
    assert lane.drain(10.0) and lane.lag == 0
    lane.close()
    assert calls == [3, 9]  # the first alone; the three waiting behind it in one call (9 <= max_rows 10)
    rows = {(e, t): float(s) for rec in sent for e, t, s in zip(rec.episode, rec.t, rec.scores["slow"], strict=True)}
    assert rows == {(e, t): float(t + 10 * e) for e in range(3) for t in range(4)}
    assert all(set((rec.episode % 2).tolist()) in ({0}, {1}) for rec in sent)  # a record holds one shard


def test_the_recorder_waits_for_full_lane_scores_then_leaves_out_a_model_whose_scores_came_late():
    from marlguard.detector.recording.assembly import EpisodeAssembler
    from marlguard.tools.lab.synthetic import synthetic_episode

    begin, pairs, end = synthetic_episode("spread", "r", 1, seed=3, steps=3)
    asm = EpisodeAssembler("set", grace_s=1.0, full_lane=("knn", "svm"), full_lane_grace_s=10.0)
    asm.add(begin, 0.0)
    for step, _ in pairs:
        asm.add(step, 0.0)
        asm.add(Verdict("r", 1, step.t, {"ensemble": 0.5}, False, "set"), 0.0)
    asm.add(end, 0.0)
    asm.add(Scores("r", "set", [1, 1, 1], [0, 1, 2], {"knn": [0.1, 0.2, 0.3]}), 0.0)
    asm.add(Scores("r", "set", [1, 1], [0, 1], {"svm": [1.0, 2.0]}), 0.0)  # svm's step 2 has not come
    asm.add(Scores("r", "other", [1], [2], {"svm": [9.0]}), 0.0)  # another set's: not this recording's
    assert asm.settle(5.0) == [] and asm.foreign["other"] == 1  # past the verdicts' grace, within the scores'
    [ep] = asm.settle(10.0)
    assert ep.late_scores() == 1 and ep.missing() == "" and ep.complete_models() == {"ensemble", "knn"}
    assert ep.content().scores[2] == {"ensemble": 0.5, "knn": 0.3}
    assert ep.content().scores[0] == {"ensemble": 0.5, "knn": 0.1, "svm": 1.0}


@pytest.mark.slow  # the process is an option (`--full-lane process`); the default is the thread, tested above
def test_detect_starts_its_full_lane_as_a_process_and_says_when_it_exits(router, three_models):
    """`detect --full-lane process` scores the full lane in a `marlguard score-lane` child, named in its ready line;
    when that child dies the detector says so and goes on."""
    import os
    import re
    import signal
    import subprocess

    from marlguard.detector.modelsets.model_set import load_model_set
    from tests.conftest import marlguard, stop

    proc = subprocess.Popen(marlguard("detect", "--connect", router, "--env", "spread", "--models", str(three_models),
                                      "--execution", load_model_set(three_models).execution, "--lanes", "full",
                                      "--full-lane", "process", "--status-every", "60"), stderr=subprocess.PIPE, text=True)
    try:
        lines = [proc.stderr.readline()]
        while not ("marlguard detect:" in lines[-1] and "ready" in lines[-1]):
            lines.append(proc.stderr.readline())
            assert lines[-1], "".join(lines)
        found = re.search(r"full lane online_linear, scored by marlguard score-lane \(pid (\d+)\)", lines[-1])
        assert found, lines[-1]
        os.kill(int(found.group(1)), signal.SIGKILL)
        line = proc.stderr.readline()
        assert f"the full lane (marlguard score-lane (pid {found.group(1)})) exited with code -9" in line, line
        assert proc.poll() is None  # the verdicts go on
    finally:
        stop(proc)


def test_a_traced_fast_lane_scoring_on_an_empty_queue_judges_every_step_in_order(router, three_models, tmp_path,
                                                                                monkeypatch):
    """MARLGUARD_IDLE_WAIT_MS=0 (score as soon as no message waits) loses no verdict, and MARLGUARD_TRACE
    writes one row per step whose stamps run in order: sent, queued, taken, scoring, scored, published."""
    import threading

    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    monkeypatch.setenv("MARLGUARD_TRACE", str(tmp_path / "trace.npz"))
    monkeypatch.setenv("MARLGUARD_IDLE_WAIT_MS", "0")
    episodes, stop_now = 3, threading.Event()
    settings = SessionSettings(connect=[router])
    with session(settings) as sess, session(settings) as own, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "verdict")], "test", "v") as vsub:
        service = DetectorService(own, load_model_set(three_models), ServiceConfig(env="spread", lanes="fast"))
        assert service.cfg.idle_wait_ms == 0.0
        thread = threading.Thread(target=service.run, args=(stop_now.is_set,))
        thread.start()
        try:
            generate_dataset(GenerateConfig(episodes=episodes, attack="random", rate=0.5, seed_range="detector_test",
                                            batch=3, out=tmp_path / "out", publish=settings, wait_detectors=30))
            verdicts = _collect(vsub, lambda got: len(got) >= episodes * 25)
        finally:
            stop_now.set()
            thread.join()
            service.close()
    assert len({(v.episode, v.t) for v in verdicts}) == episodes * 25
    trace = np.load(tmp_path / "trace.npz")
    assert sorted(zip(trace["episode"].tolist(), trace["t"].tolist(), strict=True)) == sorted((v.episode, v.t) for v in verdicts)
    stamps = np.stack([trace[f] for f in ("sent", "received", "taken", "scoring", "scored", "published")])
    assert (stamps > 0).all() and (np.diff(stamps, axis=0) >= 0).all()
    assert (trace["batch"] >= 1).all()
