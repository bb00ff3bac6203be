"""The row order a streamed reader relies on (``streams/DATASET.md``, "Row order"), checked in one pass.

Each episode's rows come in step order t = 0, 1, 2, ... once each; episodes may interleave (a live
recording's step-major order), and an episode never reappears after its last row. A reader that holds
state per open episode (the last W-1 steps of a window) then needs memory for the episodes open at once,
not for the dataset. :func:`episode_order` reads only ``run``, ``episode`` and ``t``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from marlguard.streams.datasets.dataset import Dataset, StringCodes
from marlguard.streams.errors import DatasetError

logger = logging.getLogger(__name__)


@dataclass
class EpisodeOrder:
    """Per row: ``episode``, a dense id per (run, episode) in order of first appearance, and ``t``; per
    dense id: ``first_row`` and ``last_row``; ``max_open``: the most episodes open at once."""

    episode: np.ndarray
    t: np.ndarray
    first_row: np.ndarray
    last_row: np.ndarray
    max_open: int

    def __len__(self) -> int:
        return len(self.episode)


def episode_order(ds: Dataset) -> EpisodeOrder:
    """The dense episode ids and steps of ``ds``'s rows; DatasetError naming the first row out of order."""
    run, episode, t, run_names = _read_keys(ds)
    order = np.lexsort((episode, run))  # stable: an episode's rows keep their file order
    is_start = np.ones(len(t), bool)
    is_start[1:] = (np.diff(run[order]) != 0) | (np.diff(episode[order]) != 0)
    starts = np.flatnonzero(is_start)
    group = np.cumsum(is_start) - 1  # in key order
    _check_steps(ds, t[order], np.arange(len(t)) - starts[group], order, run, episode, run_names)
    first, last = order[starts], order[np.r_[starts[1:], len(t)][: len(starts)] - 1]
    rank = np.empty(len(starts), np.int64)  # key order -> order of first appearance
    rank[np.argsort(first, kind="stable")] = np.arange(len(starts))
    dense = np.empty(len(t), np.int64)
    dense[order] = rank[group]
    first_row, last_row = np.empty_like(first), np.empty_like(last)
    first_row[rank], last_row[rank] = first, last
    max_open = _max_open(first_row, last_row)
    logger.debug("%s: %d rows, %d episodes, at most %d open at once", ds.path, len(t), len(starts), max_open)
    return EpisodeOrder(dense, t, first_row, last_row, max_open)


def _read_keys(ds: Dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """(run code, episode id, t) per row, and the runs in order of their codes."""
    runs = StringCodes()
    codes, episodes, steps = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for chunk in ds.chunks(["run", "episode", "t"]):
        codes.append(runs.encode(chunk.column("run")))
        episodes.append(chunk.column("episode").to_numpy())
        steps.append(chunk.column("t").to_numpy().astype(np.int64))
    return np.concatenate(codes), np.concatenate(episodes), np.concatenate(steps), runs.values


def _check_steps(ds, t_sorted, expected, order, run, episode, run_names) -> None:
    bad = np.flatnonzero(t_sorted != expected)
    if len(bad):
        k, row = bad[0], int(order[bad[0]])
        raise DatasetError(f"{ds.path}: episode {run_names[run[row]]}/{episode[row]}: row {row} holds step "
                           f"{t_sorted[k]}, expected step {expected[k]} (an episode's steps come in order 0, 1, "
                           f"2, ... once each, and never again after its last; DATASET.md)")


def _max_open(first_row: np.ndarray, last_row: np.ndarray) -> int:
    """The most episodes open at one row: those begun at or before it, less those ended before it."""
    if not len(first_row):
        return 0
    begun = np.arange(1, len(first_row) + 1)
    ended = np.searchsorted(np.sort(last_row), np.sort(first_row), side="left")
    return int((begun - ended).max())
