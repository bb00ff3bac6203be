"""Online learning (issue 15): the live detector's learning models against the offline replay, a restart
from the checkpoint, and episodes of the other execution mode scored with the mismatch marked.

The live test runs a real router, two real generator runs (soft execution, four episodes stepped together,
two shards) one after the other, and two detectors in turn over the same --learn-dir (the second resumes
from the first's checkpoint) with the shipped sampled set, whose verdicts therefore carry the mismatch.
The offline replay of both datasets in one uninterrupted pass must give the learning models' live scores
records and the final checkpoint exactly.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from marlguard.detector.modelsets.model_set import load_model_set
from marlguard.detector.modelsets.online import LearnConfig, OnlineLearning
from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.streams.errors import ArtifactError, UsageError
from marlguard.streams.records import MISMATCH, Scores, Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from tests.test_lanes import _collect

MODELS = ["likelihood", "online_hst", "online_linear"]  # the primary and the set's two learning models
LEARNING = ("online_hst", "online_linear")
EPISODES, SHARDS = 8, 2


@pytest.fixture(scope="module")
def shipped():
    return load_model_set(shipped_model_set_dir("spread", "sampled"), MODELS)


def _live(router, ms, learn_dir, out, seed: int, run: str) -> tuple[list, dict, str]:
    """(verdicts, learning models' live scores by (run, episode, t), status line) of one detector over one
    generator run (random overrides at rate 0.05: some episodes flagged, some not)."""
    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    settings, stop_now, steps = SessionSettings(connect=[router]), threading.Event(), EPISODES * 25
    cfg = ServiceConfig(env="spread", lanes="fast", n_shards=SHARDS, status_every_s=60, learn_dir=str(learn_dir),
                        learn=LearnConfig(checkpoint_every=3), allow_execution_mismatch=True)
    with session(settings) as sess, session(settings) as own, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "verdict")], "test", "v") as vsub, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "scores")], "test", "s") as ssub:
        service = DetectorService(own, ms, cfg)
        thread = threading.Thread(target=service.run, args=(stop_now.is_set,))
        thread.start()
        try:
            generate_dataset(GenerateConfig(episodes=EPISODES, attack="random", rate=0.05, seed=seed, batch=4,
                                            shards=SHARDS, execution="soft", run=run, out=out, publish=settings,
                                            wait_detectors=30))
            verdicts = _collect(vsub, lambda got: len(got) >= steps, timeout_s=30.0)
            blocks = _collect(ssub, lambda got: sum(b.n_rows for b in got) >= steps, timeout_s=30.0)
        finally:
            stop_now.set()
            thread.join()
            service.close()
    assert all(isinstance(b, Scores) and tuple(b.scores) == LEARNING for b in blocks)
    live = {}
    for b in blocks:
        for k, key in enumerate(zip(b.episode.tolist(), b.t.tolist(), strict=True)):
            assert (b.run, *key) not in live, "a step scored twice"
            live[b.run, *key] = {n: float(b.scores[n][k]) for n in LEARNING}
    return verdicts, live, service.status_line()


def test_live_learning_with_a_restart_equals_the_uninterrupted_offline_replay(router, shipped, tmp_path):
    from marlguard.detector.offline.online_replay import dataset_episodes, replay
    from marlguard.streams.datasets.dataset import read_dataset

    learn = tmp_path / "learn"
    v1, live1, status1 = _live(router, shipped, learn, tmp_path / "a", seed=1000, run="online-a")
    v2, live2, status2 = _live(router, shipped, learn, tmp_path / "b", seed=1100, run="online-b")
    assert f"online lane (2 models) {EPISODES} episodes scored" in status1 and "0 queued" in status2
    assert all(isinstance(v, Verdict) and v.scores[MISMATCH] == 1.0 for v in v1 + v2)  # soft on a sampled set
    assert all(set(v.scores) == {"likelihood", MISMATCH} for v in v1 + v2)

    offline = OnlineLearning(shipped.models, shipped.id)  # one pass, never stopped
    episodes = [ep for p in ("a", "b") for ep in dataset_episodes(read_dataset(tmp_path / p), shipped)]
    outcomes = replay(episodes, offline, SHARDS)
    taught = [o.taught["online_hst"] for o in outcomes]
    assert any(taught) and not all(taught), "the stream should hold episodes that teach and episodes that do not"
    live = {**live1, **live2}
    assert len(live) == 2 * EPISODES * 25
    for ep, res in zip(episodes, outcomes, strict=True):
        for name in LEARNING:
            got = np.array([live[ep.run, ep.episode, t][name] for t in range(25)])
            np.testing.assert_allclose(got, res.scores[name], rtol=0, atol=1e-9, err_msg=f"{ep.run}/{ep.episode}")

    resumed = OnlineLearning(shipped.models, shipped.id)
    assert resumed.resume(learn) and resumed.ended == 2 * EPISODES == offline.ended
    probe = episodes[0]
    for s in range(SHARDS):
        for name in LEARNING:
            assert resumed.shards[s].taught == offline.shards[s].taught
            np.testing.assert_array_equal(resumed.shards[s].models[name].score(probe.x, probe.mask),
                                          offline.shards[s].models[name].score(probe.x, probe.mask))


def test_a_resumed_learner_continues_as_one_that_never_stopped(shipped, tmp_path):
    rng = np.random.default_rng(5)
    probe = shipped.models["online_hst"]
    lo, span = probe.lo_, probe.span_
    x = [(lo + span * rng.random((25, 4, len(lo)))).astype(np.float32) for _ in range(12)]
    mask = np.ones((25, 4), np.float32)
    whole = OnlineLearning(shipped.models, shipped.id, LearnConfig(gate="own"))
    first = OnlineLearning(shipped.models, shipped.id, LearnConfig(gate="own"))
    a = [whole.end(k % 2, x[k], mask, True) for k in range(12)]
    b = [first.end(k % 2, x[k], mask, True) for k in range(6)]
    first.save(tmp_path)
    again = OnlineLearning(shipped.models, shipped.id, LearnConfig(gate="own"))
    assert again.resume(tmp_path)
    b += [again.end(k % 2, x[k], mask, True) for k in range(6, 12)]
    for one, two in zip(a, b, strict=True):
        assert one.taught == two.taught and one.taught == {n: not one.over[n] for n in LEARNING}
        for name in LEARNING:
            np.testing.assert_array_equal(one.scores[name], two.scores[name])
    assert not any(o.taught["online_linear"] and o.over["online_linear"] for o in a)  # gate own
    assert shipped.models["online_hst"] is not whole.shards[0].models["online_hst"]  # the set is never taught


def test_a_checkpoint_of_another_gate_or_set_is_refused(shipped, tmp_path):
    learner = OnlineLearning(shipped.models, shipped.id)
    learner.end(0, np.zeros((3, 4, shipped.models["online_hst"].lo_.shape[0]), np.float32), np.ones((3, 4)), False)
    learner.save(tmp_path)
    with pytest.raises(ArtifactError, match="gate"):
        OnlineLearning(shipped.models, shipped.id, LearnConfig(gate="own")).resume(tmp_path)
    with pytest.raises(ArtifactError, match="model_set"):
        OnlineLearning(shipped.models, "another").resume(tmp_path)
    with pytest.raises(UsageError, match="no model that learns online"):
        OnlineLearning({"likelihood": shipped.models["likelihood"]}, shipped.id)
    with pytest.raises(UsageError, match="gate"):
        LearnConfig(gate="always")


def test_score_learn_online_reports_the_replayed_scores_and_keeps_the_state(shipped, tmp_path, capsys):
    import pyarrow.parquet as pq

    from marlguard.detector.offline.online_replay import dataset_episodes, replay
    from marlguard.streams.datasets.dataset import read_dataset
    from marlguard.tools.cli import main
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    data = tmp_path / "soft"
    generate_dataset(GenerateConfig(episodes=6, seed=1200, execution="soft", out=data))
    args = ["score", str(data), "--models", str(shipped_model_set_dir("spread", "sampled")), "--only", ",".join(MODELS),
            "--force", "--out", str(tmp_path / "s.parquet"),
            "--learn-online", str(tmp_path / "learn"), "--learn-rate", "0.001"]
    assert main(args) == 0
    assert "online learning from the set: 6 episodes replayed" in capsys.readouterr().err
    table = pq.read_table(tmp_path / "s.parquet")
    learning = OnlineLearning(shipped.models, shipped.id, LearnConfig(lr=1e-3))
    episodes = dataset_episodes(read_dataset(data), shipped)
    outcomes = replay(episodes, learning)
    for name in LEARNING:
        column = table.column(f"score_{name}").to_numpy()
        for ep, res in zip(episodes, outcomes, strict=True):
            np.testing.assert_array_equal(column[ep.rows], res.scores[name])
    assert learning.shards[0].models["online_linear"].lr == 1e-3
    assert main(args) == 0  # a second pass resumes from the first's state
    assert "online learning resumed: 6 episodes replayed" in capsys.readouterr().err
    assert main(args[:-1] + ["0.01"]) == 2  # another step than the checkpoint's: refused, one line
    assert "a checkpoint of lr 0.001, not 0.01" in capsys.readouterr().err
    inside = [*args[:-3], str(shipped_model_set_dir("spread", "sampled") / "learn")]
    assert main(inside) == 2 and "go outside the model set's folder" in capsys.readouterr().err


@pytest.mark.slow
def test_the_drift_experiment_runs_small_and_reports_every_block(tmp_path):
    from marlguard.tools.lab.online_drift import DriftConfig, format_drift, run_drift

    result = run_drift(DriftConfig(str(tmp_path), clean=8, clean_per_attacked=4, block=4,
                                   variants=(("verdicts", 1e-4),)))
    assert {r.variant for r in result.rows} == {"frozen", "learning (verdicts, lr 0.0001)"}
    assert {(r.block, r.clean, r.attacked) for r in result.rows} == {(0, 4, 1), (1, 4, 1)}
    assert all(r.taught == 0 for r in result.rows if r.variant == "frozen")
    assert "| learning (verdicts, lr 0.0001) |" in format_drift(result)
