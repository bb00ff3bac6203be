"""Windows of a whole dataset, with what the evaluation needs beside them (labels, episodes, t).

Only observations and executed actions enter ``x``; truth columns, when the dataset has them, become
``y`` (overridden at t) and ``compromised`` for scoring, never model input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marlguard.detector.features import DEFAULT_WINDOW, dataset_windows, step_features
from marlguard.streams.datasets.dataset import Dataset
from marlguard.streams.envspec import EnvSpec


@dataclass
class Windows:
    """``x`` (R, W, D) float32 raw (unnormalised) windows, ``mask`` (R, W); per row ``episode`` (a dense id
    unique per run and episode) and ``t``; ``y`` and ``compromised`` when truth is known."""

    spec: EnvSpec
    x: np.ndarray
    mask: np.ndarray
    episode: np.ndarray
    t: np.ndarray
    y: np.ndarray | None = None
    compromised: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.x)

    def subset(self, rows: np.ndarray) -> Windows:
        y = None if self.y is None else self.y[rows]
        comp = None if self.compromised is None else self.compromised[rows]
        return Windows(self.spec, self.x[rows], self.mask[rows], self.episode[rows], self.t[rows], y, comp)


def dataset_features(ds: Dataset) -> np.ndarray:
    """(R, D) feature rows of a dataset: every agent's observation, then every executed action."""
    return step_features([ds.obs(i) for i in range(ds.spec.n_agents)], ds.actions())


def episode_keys(ds: Dataset) -> np.ndarray:
    """A dense integer per (run, episode), in first-appearance order."""
    runs = np.asarray(ds.column("run"), dtype=object)
    eps = ds.column("episode").astype(np.uint64)
    keys = np.char.add(runs.astype(str), np.char.add("/", eps.astype(str)))
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))
    return rank[inverse].astype(np.int64)


def windows_of(ds: Dataset, window: int = DEFAULT_WINDOW) -> Windows:
    episode = episode_keys(ds)
    t = ds.column("t").astype(np.int64)
    x, mask = dataset_windows(dataset_features(ds), episode, t, window)
    y = ds.column("overridden").astype(bool) if ds.has_truth else None
    comp = ds.column("compromised").astype(np.int64) if ds.has_truth else None
    return Windows(ds.spec, x, mask, episode, t, y, comp)
