"""The truth columns never reach a model: a dataset scored with and without them gets the same scores.

overridden, compromised, attack, setting and rate (streams/datasets/schema.py TRUTH_COLUMNS) say which steps
were attacked; a model that read any of them would score a labelled test set better than live streams,
which carry none. Every model of a small set fitted here (every registered model that needs no exported
policy, one epoch) scores a tiny attacked dataset and its copy with the truth columns dropped.
"""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.detector.models.registry import REGISTRY
from marlguard.detector.modelsets.training import FitConfig, fit_model_set
from marlguard.detector.offline.scoring import score_dataset
from marlguard.streams.datasets.dataset import EXECUTION_KEY, read_dataset, to_numpy
from marlguard.streams.datasets.schema import TRUTH_COLUMNS
from marlguard.streams.datasets.writer import DatasetWriter
from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

MODELS = tuple(name for name in REGISTRY if not REGISTRY[name].needs_policy)


def without_truth(ds, path):
    """``ds`` written again at ``path`` with every truth column dropped (rows and episodes as they were)."""
    cols = {name: to_numpy(ds.read_columns([name]).column(0)) for name in ds.columns if name not in TRUTH_COLUMNS}
    writer = DatasetWriter(path, ds.spec.name, ds.meta["team_id"], "unknown", has_truth=False,
                           extra={EXECUTION_KEY: ds.execution})
    writer.add_columns(cols)
    for info in ds.episodes:
        writer.add_episode(info)
    writer.close()
    return read_dataset(path)


@pytest.mark.timeout(120)
def test_scores_are_the_same_with_the_truth_columns_dropped(tmp_path):
    def make(name, attack, seed, episodes=8, rate=0.5):
        cfg = GenerateConfig(env="deception", attack=attack, rate=rate, episodes=episodes, seed=seed,
                             execution="sampled", seed_range="detector_train", out=tmp_path / name)
        generate_dataset(cfg)
        return read_dataset(tmp_path / name)

    train = [make("clean", "none", 5_000_000), make("attacked", "random", 5_100_000)]
    ms = fit_model_set(train, None, FitConfig(models=MODELS, epochs=1, hidden=8, primary="predictive_lstm"))
    test = make("test", "random", 5_200_000, episodes=4, rate=0.25)
    stripped = without_truth(test, tmp_path / "stripped")
    assert test.has_truth and not stripped.has_truth and not set(TRUTH_COLUMNS) & set(stripped.columns)
    scores, _, blamed, index = score_dataset(test, ms)
    scores_bare, _, blamed_bare, _ = score_dataset(stripped, ms)
    assert index.y.any() and set(scores) == set(MODELS)
    for name in MODELS:
        np.testing.assert_array_equal(scores_bare[name], scores[name], err_msg=name)
    np.testing.assert_array_equal(blamed_bare, blamed)
    assert not (blamed == 0).any()  # the primary (predictive LSTM) never blames deception's adversary, agent 0
