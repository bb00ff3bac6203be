"""Windows of a dataset, with what the evaluation needs beside them (labels, episodes, t).

Only observations and executed actions enter ``x``; truth columns, when the dataset has them, become
``y`` (overridden at t) and ``compromised`` for scoring, never model input.

:func:`windows_of` builds every window at once (training: the models need them all in memory).
:func:`stream_windows` builds the same windows chunk by chunk for offline scoring: per chunk of rows,
X_t = [f_{t-W+1}, ..., f_t] takes its earlier rows from the chunk or from the carry, the last W-1 rows of
each episode still open at the chunk's start; memory is one chunk's windows plus the carry of the open
episodes, whatever the dataset's size. It relies on the row order of ``streams/DATASET.md`` (checked by
:func:`step_index` before any window is built); :class:`StepIndex` is what scoring keeps of every row.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from marlguard.detector.features import DEFAULT_WINDOW, dataset_windows, step_features
from marlguard.streams.datasets.dataset import CHUNK_ROWS, Dataset, StringCodes, to_numpy
from marlguard.streams.datasets.order import episode_order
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


Cell = tuple[str, str, float]


@dataclass
class StepIndex:
    """Per row of a dataset (file order): ``episode`` (dense id per run and episode, in order of first
    appearance, as :func:`episode_keys`), ``t``; with truth ``y``, ``compromised`` and ``cell`` (an index
    into ``cell_keys``, the (attack, setting, rate) of the row); per episode ``last_row``."""

    spec: EnvSpec
    episode: np.ndarray
    t: np.ndarray
    last_row: np.ndarray
    y: np.ndarray | None = None
    compromised: np.ndarray | None = None
    cell: np.ndarray | None = None
    cell_keys: tuple[Cell, ...] = ()

    def __len__(self) -> int:
        return len(self.episode)

    @property
    def cells(self) -> list[Cell]:
        """The attack x setting x rate cells of the attacked episodes, sorted."""
        return sorted(k for k in self.cell_keys if k[0] != "none")

    def in_cell(self, key: Cell) -> np.ndarray:
        return self.cell == self.cell_keys.index(key)

    @property
    def clean(self) -> np.ndarray:
        """Rows of clean episodes (attack "none")."""
        none = [k for k, key in enumerate(self.cell_keys) if key[0] == "none"]
        return np.isin(self.cell, none)


def step_index(ds: Dataset) -> StepIndex:
    """The StepIndex of ``ds``, its row order checked (DatasetError naming the first row out of order)."""
    order = episode_order(ds)
    index = StepIndex(ds.spec, order.episode, order.t, order.last_row)
    if ds.has_truth:
        _add_truth(ds, index)
    return index


def _add_truth(ds: Dataset, index: StepIndex) -> None:
    attacks, settings = StringCodes(), StringCodes()
    parts: dict[str, list[np.ndarray]] = {"y": [], "compromised": [], "attack": [], "setting": [], "rate": []}
    for chunk in ds.chunks(["overridden", "compromised", "attack", "setting", "rate"]):
        parts["y"].append(to_numpy(chunk.column("overridden")).astype(bool))
        parts["compromised"].append(to_numpy(chunk.column("compromised")).astype(np.int64))
        parts["attack"].append(attacks.encode(chunk.column("attack")))
        parts["setting"].append(settings.encode(chunk.column("setting")))
        parts["rate"].append(to_numpy(chunk.column("rate")))
    y, compromised, attack, setting, rate = (np.concatenate(v) if v else np.zeros(0) for v in parts.values())
    index.y, index.compromised = y.astype(bool), compromised.astype(np.int64)
    index.cell, index.cell_keys = _cells(attack.astype(np.int64), attacks.values, setting.astype(np.int64),
                                         settings.values, rate)


def _cells(attack, attacks: list[str], setting, settings: list[str], rate) -> tuple[np.ndarray, tuple[Cell, ...]]:
    """Per row the index of its (attack, setting, rate) among the distinct ones, and those, in code order."""
    rate_values, rate_code = np.unique(rate, return_inverse=True)
    n_settings, n_rates = max(len(settings), 1), max(len(rate_values), 1)
    keys, cell = np.unique((attack * n_settings + setting) * n_rates + rate_code, return_inverse=True)
    a, rest = np.divmod(keys, n_settings * n_rates)
    s, r = np.divmod(rest, n_rates)
    return cell, tuple((attacks[i], settings[j], float(rate_values[k])) for i, j, k in zip(a, s, r, strict=True))


def feature_chunks(ds: Dataset, rows: int = CHUNK_ROWS) -> Iterator[np.ndarray]:
    """:func:`dataset_features` of ``ds`` in chunks of ``rows`` rows, in file order."""
    n = ds.spec.n_agents
    names = [f"obs_{i}" for i in range(n)] + [f"action_{i}" for i in range(n)]
    for chunk in ds.chunks(names, rows):
        actions = np.stack([to_numpy(chunk.column(f"action_{i}")) for i in range(n)], axis=1)
        yield step_features([to_numpy(chunk.column(f"obs_{i}")) for i in range(n)], actions)


@dataclass
class _Carry:
    """The last W-1 feature rows of each episode open at a chunk boundary, with their episode and t."""

    f: np.ndarray
    episode: np.ndarray
    t: np.ndarray


def stream_windows(ds: Dataset, index: StepIndex, window: int = DEFAULT_WINDOW,
                   rows: int = CHUNK_ROWS) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(first row, x, mask) per chunk of ``rows`` rows: the windows :func:`windows_of` gives those rows."""
    carry, start = None, 0
    for f in feature_chunks(ds, rows):
        end = start + len(f)
        if carry is None:
            carry = _Carry(np.zeros((0, f.shape[1]), np.float32), np.zeros(0, np.int64), np.zeros(0, np.int64))
        x, mask, carry = _chunk_windows(f, index.episode[start:end], index.t[start:end], carry, window,
                                        index.last_row, end)
        yield start, x, mask
        start = end


def _chunk_windows(f, episode, t, carry: _Carry, window: int, last_row, end: int):
    """Windows of one chunk's rows from the chunk and the carry; the carry for the next chunk."""
    ext_f = np.concatenate([carry.f, f, np.zeros((1, f.shape[1]), np.float32)])  # last: the padding row
    ext_ep, ext_t = np.concatenate([carry.episode, episode]), np.concatenate([carry.t, t])
    order = np.lexsort((ext_t, ext_ep))  # an episode's rows side by side, in step order
    pos = np.empty(len(order), np.int64)
    pos[order] = np.arange(len(order))
    lags = np.arange(window - 1, -1, -1)  # slot j of a window holds the row lag W-1-j before its own
    valid = t[:, None] >= lags  # row t - lag exists; it sits lag places before row t in that order
    src = np.where(valid, order[np.maximum(pos[len(carry.t):, None] - lags, 0)], len(ext_f) - 1)
    sorted_ep = ext_ep[order]
    group_end = np.r_[np.flatnonzero(sorted_ep[1:] != sorted_ep[:-1]), len(order) - 1]
    to_end = group_end[np.searchsorted(group_end, np.arange(len(order)))] - np.arange(len(order))
    keep = order[(to_end < window - 1) & (last_row[sorted_ep] >= end)]
    return ext_f[src], valid.astype(np.float32), _Carry(ext_f[keep], ext_ep[keep], ext_t[keep])
