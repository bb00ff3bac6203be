"""The live detector's two lanes, with a real router, a real generator and a small set fitted here.

The set holds three models: online_linear (primary), knn (its sequential statistic's model) and random_forest;
the fast lane is the first two, in every verdict; the full lane random_forest, in scores records.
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

MODELS = ("online_linear", "knn", "random_forest")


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
    cfg = FitConfig(models=MODELS, primary="online_linear", sequential_base="knn")
    return fit_model_set([read_dataset(p) for p in paths], None, cfg).save(folder / "set")


def test_the_fast_lane_is_the_primary_and_the_sequential_base(three_models):
    from marlguard.detector.modelsets.model_set import load_model_set

    ms = load_model_set(three_models)
    assert lanes_of(ms) == (["online_linear", "knn"], ["random_forest"]) and default_lanes(ms) == "full"
    alone = load_model_set(three_models, ["online_linear"])
    assert lanes_of(alone) == (["online_linear"], []) and default_lanes(alone) == "fast"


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


def _live_run(router, models, out, episodes: int) -> tuple[list, list, str]:
    """(verdicts, scores records, the final status line) of a detector (in-process, its own thread and
    session) judging ``episodes`` episodes of a real generator run (in-process too, written to ``out``)."""
    import threading

    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    steps, stop_now = episodes * 25, threading.Event()
    settings = SessionSettings(connect=[router])
    with session(settings) as sess, session(settings) as own, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "verdict")], "test", "v") as vsub, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "scores")], "test", "s") as ssub:
        service = DetectorService(own, models, ServiceConfig(env="spread", status_every_s=60))
        worker = threading.Thread(target=service.run, args=(stop_now.is_set,))
        worker.start()
        try:
            generate_dataset(GenerateConfig(episodes=episodes, attack="random", rate=0.5, seed_range="detector_test",
                                            batch=3, out=out, publish=settings, wait_detectors=30))
            verdicts = _collect(vsub, lambda got: len(got) >= steps)
            blocks = _collect(ssub, lambda got: sum(b.n_rows for b in got) >= steps)
        finally:
            stop_now.set()
            worker.join()
            service.close()
        assert vsub.get(timeout_s=0.3) is None and ssub.get(timeout_s=0.3) is None, "more than one a step"
        return verdicts, blocks, service.status_line()


def test_every_step_has_a_verdict_and_a_full_lane_score_equal_to_offline(router, three_models, tmp_path):
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.offline.scoring import score_dataset
    from marlguard.streams.datasets.dataset import read_dataset

    ms = load_model_set(three_models)
    steps = 6 * 25
    verdicts, blocks, status = _live_run(router, ms, tmp_path / "run", 6)
    assert "full lane (1 models) lag 0 steps" in status and f"{steps} steps scored" in status
    assert all(isinstance(v, Verdict) and set(v.scores) == {"online_linear", "knn"} for v in verdicts)
    assert all(isinstance(b, Scores) and list(b.scores) == ["random_forest"] for b in blocks)
    live = {(v.run, v.episode, v.t): dict(v.scores) for v in verdicts}
    rows = Counter()
    for b in blocks:
        for k, (episode, t) in enumerate(zip(b.episode.tolist(), b.t.tolist(), strict=True)):
            rows[b.run, episode, t] += 1
            live[b.run, episode, t]["random_forest"] = float(b.scores["random_forest"][k])
    assert len(live) == steps and set(rows) == set(live) and set(rows.values()) == {1}
    ds = read_dataset(tmp_path / "run")
    offline = score_dataset(ds, ms)[0]
    for k, key in enumerate(zip(ds.column("run").tolist(), ds.column("episode").tolist(), ds.column("t").tolist(),
                                strict=True)):
        for name in MODELS:
            assert abs(live[key][name] - offline[name][k]) <= 1e-6, (key, name)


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
            assert list(fast.fast.models) == ["online_linear", "knn"]
            assert list(both.full.models) == ["random_forest"] and "full lane (1 models) lag 0" in both.status_line()
            assert _lanes_text(both) == "fast lane online_linear, knn; full lane random_forest"
            assert _lanes_text(fast) == "online_linear, knn"
        finally:
            fast.close()
            both.close()
