"""The offline replay of online learning: a dataset's episodes through the rule of detector/modelsets/online.py.

Each episode is judged as the live detector judges it (complete; no alarm of the set's sequential detector;
no flagged verdict of its primary), then, in dataset order, per shard (episode id mod ``shards``), every
learning model scores it as it is and learns it if it may (:meth:`OnlineLearning.end`). Run over a dataset
written from the same stream (``generate --out`` of the run that published it, or the same seeds), with the
same shard count, gate and starting state, it ends in the live detector's state, and its scores are the
scores records the live detector published for those models (tests/test_online_learning.py).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from marlguard.detector.modelsets.model_set import ModelSet
from marlguard.detector.modelsets.online import OnlineLearning, Outcome
from marlguard.detector.offline.alarms import alarm_rows
from marlguard.detector.windows import Windows, step_index, windows_of
from marlguard.streams.datasets.dataset import Dataset


@dataclass
class ReplayEpisode:
    """One episode of a dataset: its keys, its rows (file order, t order), windows and how it was judged."""

    run: str
    episode: int
    rows: np.ndarray
    x: np.ndarray
    mask: np.ndarray
    judged_normal: bool
    attacked: bool = False  # truth: any overridden step (for reports; never used to judge)
    y: np.ndarray | None = None  # overridden per step


def judged(ds: Dataset, ms: ModelSet) -> tuple[Windows, np.ndarray]:
    """(the dataset's windows, per dense episode whether the set's verdicts judged it normal): no step
    flagged by the primary, no alarm of the sequential detector, every step from 0 on present."""
    w = windows_of(ds, ms.window)
    index = step_index(ds)
    fast = {ms.primary} | ({ms.sequential.base} if ms.sequential is not None else set())
    scores, _ = dataclasses.replace(ms, models={n: ms.models[n] for n in fast}).score_all(w.x, w.mask)  # + per agent
    flagged = scores[ms.primary] > ms.models[ms.primary].threshold_
    n = int(w.episode.max()) + 1 if len(w) else 0
    normal = np.ones(n, bool)
    normal[np.unique(w.episode[flagged])] = False
    rows, _ = alarm_rows(index, scores, ms)
    normal[index.episode[rows]] = False
    counts, last = np.bincount(w.episode, minlength=n), np.zeros(n, np.int64)
    np.maximum.at(last, w.episode, w.t)
    normal &= counts == last + 1
    return w, normal


def dataset_episodes(ds: Dataset, ms: ModelSet) -> list[ReplayEpisode]:
    """The dataset's episodes in dataset order (their first rows'), each with its windows and judgement."""
    w, normal = judged(ds, ms)
    keys = ds.read_columns(["run", "episode"])
    runs, ids = keys.column("run").to_pylist(), keys.column("episode").to_pylist()
    order = np.argsort(w.episode, kind="stable")
    bounds = np.r_[0, np.flatnonzero(np.diff(w.episode[order])) + 1, len(order)]
    out = []
    for k in range(len(bounds) - 1):
        rows = order[bounds[k]:bounds[k + 1]]
        rows = rows[np.argsort(w.t[rows], kind="stable")]
        y = None if w.y is None else w.y[rows]
        out.append(ReplayEpisode(runs[rows[0]], int(ids[rows[0]]), rows, w.x[rows], w.mask[rows],
                                 bool(normal[w.episode[rows[0]]]), bool(y is not None and y.any()), y))
    return out


def replay(episodes: list[ReplayEpisode], learning: OnlineLearning, shards: int = 1) -> list[Outcome]:
    """Every episode's end in the order given, per shard: the learning models' scores and what they learnt."""
    return [learning.end(ep.episode % shards, ep.x, ep.mask, ep.judged_normal) for ep in episodes]


def replayed_scores(n_rows: int, episodes: list[ReplayEpisode], outcomes: list[Outcome]) -> dict[str, np.ndarray]:
    """Each learning model's replayed score per dataset row (file order)."""
    names = list(outcomes[0].scores) if outcomes else []
    out = {n: np.full(n_rows, np.nan) for n in names}
    for ep, res in zip(episodes, outcomes, strict=True):
        for n in names:
            out[n][ep.rows] = res.scores[n]
    return out
