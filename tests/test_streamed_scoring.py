"""Streamed offline scoring: windows built chunk by chunk equal the whole dataset's, and so do the scores,
flags and reports, whatever the chunk size and however episodes interleave (DATASET.md, row order)."""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.detector.modelsets.model_set import load_model_set
from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.detector.offline.scoring import SCORE_BATCH, score_dataset, truth_report
from marlguard.detector.windows import step_index, stream_windows, windows_of
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.datasets.dataset import DatasetWriter, concat_datasets, read_dataset
from marlguard.streams.datasets.schema import EpisodeInfo
from marlguard.streams.errors import DatasetError
from marlguard.tools.lab.generate import GenerateConfig, generate_dataset
from marlguard.tools.lab.synthetic import synthetic_episode


def synthetic(path, episodes=5, step_major=False, steps=25):
    eps = [synthetic_episode("deception", "s", e, 10 + e, steps - e, attacked=e % 2 == 1) for e in range(episodes)]
    with DatasetWriter(path, "deception", "ab" * 32, "demo") as w:
        rows = [(k, t) for t in range(steps) for k in range(episodes)] if step_major else \
               [(k, t) for k in range(episodes) for t in range(steps)]
        for k, t in rows:
            if t < len(eps[k][1]):
                w.add(*eps[k][1][t])
        for begin, _, end in eps:
            w.add_episode(EpisodeInfo.from_records(begin, end))
    return read_dataset(path)


@pytest.mark.parametrize("step_major", [False, True])
@pytest.mark.parametrize("rows", [1, 3, 7, 25, 64, 10_000])
@pytest.mark.parametrize("window", [1, 4])
def test_streamed_windows_are_the_whole_datasets(tmp_path, step_major, rows, window):
    ds = synthetic(tmp_path / "d", step_major=step_major)
    whole = windows_of(ds, window)
    index = step_index(ds)
    parts = list(stream_windows(ds, index, window, rows))
    assert [p[0] for p in parts] == list(range(0, len(ds), rows))
    assert np.array_equal(np.concatenate([p[1] for p in parts]), whole.x)
    assert np.array_equal(np.concatenate([p[2] for p in parts]), whole.mask)
    assert np.array_equal(index.episode, whole.episode) and np.array_equal(index.t, whole.t)
    assert np.array_equal(index.y, whole.y) and np.array_equal(index.compromised, whole.compromised)


def whole_file_scores(ds, ms):
    """Scoring as it was before streaming: every window of the file at once, then batches."""
    w = windows_of(ds, ms.window)
    scores = {name: np.empty(len(w)) for name in ms.models}
    for start in range(0, len(w), SCORE_BATCH):
        part, _ = ms.score_all(w.x[start:start + SCORE_BATCH], w.mask[start:start + SCORE_BATCH])
        for name in ms.models:
            scores[name][start:start + len(part[name])] = part[name]
    return scores, ms.flags(scores)


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    folder = tmp_path_factory.mktemp("real")
    for name, attack, rate, seed in (("clean", "none", 0.0, 100), ("random", "random", 0.5, 200),
                                     ("timed", "timed", 0.25, 300)):
        generate_dataset(GenerateConfig(env="spread", attack=attack, rate=rate, episodes=40, seed=seed,
                                        out=folder / name))
    ds = concat_datasets([read_dataset(folder / n) for n in ("random", "timed", "clean")])
    return ds, load_model_set(shipped_model_set_dir("spread", DEFAULT_EXECUTION))


def test_scores_flags_and_reports_do_not_depend_on_the_chunk_size(real):
    ds, ms = real
    want_scores, want_flags = whole_file_scores(ds, ms)
    reports = []
    for chunk_rows in (37, 4 * SCORE_BATCH):
        scores, flags, attributed, index = score_dataset(ds, ms, chunk_rows=chunk_rows)
        for name in ms.models:
            np.testing.assert_allclose(scores[name], want_scores[name], rtol=1e-6, atol=1e-6)  # float32 models: 1e-6 is a few ulp at |s| ~ 8
            assert np.array_equal(flags[name], want_flags[name])
        reports.append(truth_report(ds, index, scores, flags, attributed, ms))
    assert reports[0][2] == reports[1][2] and "white random" in reports[0][2] and "white timed" in reports[0][2]
    assert reports[0][0] == reports[1][0]


def test_scores_do_not_depend_on_the_number_of_scoring_threads(real):
    ds, ms = real  # the whole shipped set; 500-row chunks: several batches in flight at once
    want, _, want_blamed, _ = score_dataset(ds, ms, chunk_rows=500, workers=1)
    got, _, blamed, _ = score_dataset(ds, ms, chunk_rows=500, workers=3)  # 3 threads, 4 batches in flight
    for name in ms.models:
        assert np.array_equal(got[name], want[name]), name
    assert np.array_equal(got.agents, want.agents) and np.array_equal(blamed, want_blamed)
    assert "engine" not in vars(ms.models[ms.primary])  # its reference rescoring leaves the shared model as it was


def test_interleaved_episodes_score_as_episode_after_episode(real, tmp_path):
    ds, ms = real
    pairs = list(read_dataset(ds.parts[0].steps.path.parent).records())
    by_step = sorted(range(len(pairs)), key=lambda k: (pairs[k][0].t, pairs[k][0].episode))
    with DatasetWriter(tmp_path / "mixed", "spread", ds.meta["team_id"], "demo") as w:
        for k in by_step:
            w.add(*pairs[k])
    mixed = read_dataset(tmp_path / "mixed")
    base = score_dataset(read_dataset(ds.parts[0].steps.path.parent), ms)[0]
    got, _, _, index = score_dataset(mixed, ms, chunk_rows=101)
    assert index.episode[:3].tolist() == [0, 1, 2]  # step 0 of the first three episodes
    for name in ms.models:
        np.testing.assert_allclose(got[name], base[name][by_step], rtol=0, atol=1e-6)


def test_a_dataset_out_of_order_is_refused_before_scoring(real, tmp_path):
    _, ms = real
    eps = [synthetic_episode("spread", "s", e, e, 5) for e in range(2)]
    with DatasetWriter(tmp_path / "d", "spread", ms.team_id, "demo") as w:
        for _, pairs, _ in (eps[0], eps[1], eps[0]):  # episode 0 again after its end
            for pair in pairs:
                w.add(*pair)
    with pytest.raises(DatasetError, match="row 10 holds step 0, expected step 5"):
        score_dataset(read_dataset(tmp_path / "d"), ms)


def test_score_takes_the_number_of_scoring_threads(real, tmp_path):
    import pyarrow.parquet as pq

    from marlguard.tools.cli import main

    path = str(real[0].parts[0].steps.path.parent)
    assert main(["score", path, "--only", "likelihood", "--workers", "0"]) == 2
    for workers in ("1", "3"):
        assert main(["score", path, "--only", "likelihood", "--workers", workers, "--out", str(tmp_path / f"{workers}.parquet")]) == 0
    one, three = (pq.read_table(tmp_path / f"{w}.parquet") for w in ("1", "3"))
    assert one.column("score_likelihood").equals(three.column("score_likelihood"))


def test_two_scoring_threads_by_default_only_where_a_core_is_free():
    from marlguard.detector.offline.scoring import default_workers

    assert [default_workers(2, 0.4), default_workers(2, 1.0), default_workers(2, 1.2), default_workers(2, 10.0)] == [2, 2, 1, 1]
    assert default_workers(1, 0.0) == 1 and default_workers(16, 3.0) == 2
