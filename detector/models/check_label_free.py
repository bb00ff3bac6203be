"""The label-free check of the detector protocol: what names an episode carries no label into its scores.

Begin records and datasets carry each episode's seed (what reproduces the environment's reset), its run id
and its episode id. None of them may move a score: the streams that decide when an attack fires are keyed
by a run secret the detector never sees (generator/rollout/execution.py), default run ids are neutral, and
a detector judges what agents observed and executed. The check scores a dataset with a fitted detector,
then a copy of it in which every run id, episode id and seed is replaced by random values (rows, order and
everything else unchanged), and requires the same scores bit for bit:

    from marlguard.detector.models.check_label_free import check_label_free
    check_label_free(fitted_model, "test.parquet")      # AssertionError if a name moved a score
"""

from __future__ import annotations

import copy
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from marlguard.detector.models.base import Detector
from marlguard.detector.windows import windows_of
from marlguard.streams.datasets.dataset import EXECUTION_KEY, Dataset, read_dataset, to_numpy
from marlguard.streams.datasets.schema import INT64_MAX
from marlguard.streams.datasets.writer import DatasetWriter


def check_label_free(model: Detector, dataset: Dataset | str | Path, seed: int = 0) -> None:
    """AssertionError unless the fitted ``model`` scores ``dataset`` and its copy with random run ids,
    episode ids and seeds (drawn from ``seed``) exactly alike."""
    ds = dataset if isinstance(dataset, Dataset) else read_dataset(dataset)
    with tempfile.TemporaryDirectory(prefix="marlguard-label-free-") as tmp:
        renamed = renamed_copy(ds, Path(tmp) / "renamed", np.random.default_rng(seed))
        before, after = _scores(model, ds), _scores(model, renamed)
    np.testing.assert_array_equal(after, before, err_msg=f"{type(model).__name__}: scores changed when the run "
                                  "ids, episode ids and seeds of the episodes were replaced")


def _scores(model: Detector, ds: Dataset) -> np.ndarray:
    w = windows_of(ds, model.window)
    return copy.deepcopy(model).score(w.x, w.mask)  # a copy: scoring must not learn from what it scores


def renamed_copy(ds: Dataset, path: Path, rng: np.random.Generator) -> Dataset:
    """``ds`` written again at ``path`` with each run id, each (run, episode) id and each seed replaced by a
    random one; the rows and every other column as they were (a small dataset: read whole)."""
    cols = {name: to_numpy(ds.read_columns([name]).column(0)) for name in ds.columns}
    rows = list(zip(cols["run"].tolist(), cols["episode"].tolist(), strict=True))
    keys = list(dict.fromkeys(rows + [(e.run, e.episode) for e in ds.episodes]))  # episodes without rows too
    ids = dict(zip(keys, _distinct(rng, len(keys)).tolist(), strict=True))
    old_runs = list(dict.fromkeys(run for run, _ in keys))
    runs = {r: f"r{int(x):016x}" for r, x in zip(old_runs, _distinct(rng, len(old_runs)), strict=True)}
    cols["episode"] = np.array([ids[k] for k in rows], np.int64)
    cols["run"] = np.array([runs[r] for r, _ in rows], object)
    writer = DatasetWriter(path, ds.spec.name, ds.meta["team_id"], "unknown", has_truth=ds.has_truth,
                           extra={EXECUTION_KEY: ds.execution})
    writer.add_columns(cols)
    for info in ds.episodes:
        writer.add_episode(dataclasses.replace(info, run=runs[info.run], episode=ids[(info.run, info.episode)],
                                               seed=int(rng.integers(INT64_MAX))))
    writer.close()
    return read_dataset(path)


def _distinct(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` distinct random non-negative int64 values."""
    while True:
        values = rng.integers(0, INT64_MAX, n)
        if len(np.unique(values)) == n:
            return values
