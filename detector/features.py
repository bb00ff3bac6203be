"""Detector inputs: masked windows of the last W steps of every agent's observation and executed action.

Per step t of an episode the feature row is f_t = [o_t^1, ..., o_t^N, a_t^1, ..., a_t^N] (observations
then executed 5-vectors, float32; never rewards, world state or truth). The window of step t is

    X_t = [f_{t-W+1}, ..., f_t]   with   mask_t[j] = 1  iff  t-W+1+j >= 0,

rows before the episode's first step being zeros with mask 0, so every step, the first included, gets a
verdict. :func:`episode_windows` (batch) and :class:`EpisodeRows` (live, one step at a time) build the
same arrays from the same rows; tests hold them equal.
"""

from __future__ import annotations

import numpy as np

from marlguard.streams.envspec import ACTION_DIM, EnvSpec

DEFAULT_WINDOW = 4


def feature_size(spec: EnvSpec) -> int:
    return sum(spec.obs_sizes) + spec.n_agents * ACTION_DIM


def step_features(obs: list[np.ndarray], actions: np.ndarray) -> np.ndarray:
    """Feature rows f: ``obs[i]`` (..., obs_i), ``actions`` (..., N, 5) -> (..., D) float32."""
    acts = np.asarray(actions, dtype=np.float32)
    flat = acts.reshape(*acts.shape[:-2], -1)
    return np.concatenate([*(np.asarray(o, dtype=np.float32) for o in obs), flat], axis=-1)


def episode_windows(rows: np.ndarray, window: int = DEFAULT_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Windows of every step of one episode: ``rows`` (T, D) -> X (T, W, D), mask (T, W) float32."""
    t_len, d = rows.shape
    padded = np.concatenate([np.zeros((window - 1, d), np.float32), rows.astype(np.float32)])
    idx = np.arange(t_len)[:, None] + np.arange(window)[None, :]
    x = padded[idx]
    mask = (idx >= window - 1).astype(np.float32)
    return x, mask


def dataset_windows(features: np.ndarray, episode_ids: np.ndarray, t: np.ndarray,
                    window: int = DEFAULT_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Windows for dataset rows in their own order: ``features`` (R, D), one episode id and t per row.

    Rows of an episode must be present for every t (as datasets hold whole episodes); rows may be in any
    order. Output row k is the window of row k.
    """
    order = np.lexsort((t, episode_ids))
    x = np.empty((len(features), window, features.shape[1]), np.float32)
    mask = np.empty((len(features), window), np.float32)
    sorted_ids = episode_ids[order]
    bounds = np.flatnonzero(np.diff(sorted_ids)) + 1
    for chunk in np.split(order, bounds):
        ts = t[chunk]
        if not np.array_equal(ts, np.arange(len(chunk))):
            raise ValueError(f"episode {episode_ids[chunk[0]]} does not hold steps 0..{len(chunk) - 1}")
        x[chunk], mask[chunk] = episode_windows(features[chunk], window)
    return x, mask


class EpisodeRows:
    """The live counterpart: the feature rows of one episode as they arrive, windows read at scoring time.

    Row t sits at index t + W - 1 of a zero-padded array (grown by doubling, so an episode costs memory for
    the steps it has, whatever length its begin announces); ``window(t)`` is the slice ending at t with its
    mask, the same arrays :func:`episode_windows` gives. A step that never arrived stays a zero row with
    mask 0: a gap is masked, never bridged. Reading windows only when a micro-batch is scored turns the
    per-step work into one row copy.
    """

    def __init__(self, d: int, window: int = DEFAULT_WINDOW, capacity: int = 32):
        self.window = window
        self.rows = np.zeros((capacity + window - 1, d), np.float32)
        self.present = np.zeros(capacity + window - 1, np.float32)

    def put(self, t: int, row: np.ndarray) -> None:
        at = t + self.window - 1
        if at >= len(self.rows):
            grow = max(at + 1, 2 * len(self.rows))
            self.rows = np.concatenate([self.rows, np.zeros((grow - len(self.rows), self.rows.shape[1]), np.float32)])
            self.present = np.concatenate([self.present, np.zeros(grow - len(self.present), np.float32)])
        self.rows[at] = row
        self.present[at] = 1.0

    def window_of(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """(W, D) rows and (W,) mask of step t's window (views: copy before the next ``put``)."""
        return self.rows[t : t + self.window], self.present[t : t + self.window]


class Normalizer:
    """Per-feature standardisation z = (x - mean) / std, fitted on training rows only and saved with a model.

    Masked (padding) slots stay exactly zero after normalisation, so padding never looks like data.
    """

    def __init__(self, eps: float = 1e-6):
        self.eps = eps

    def fit(self, rows: np.ndarray) -> Normalizer:
        rows = np.asarray(rows, dtype=np.float64)
        self.mean_ = rows.mean(axis=0).astype(np.float32)
        self.std_ = np.maximum(rows.std(axis=0), self.eps).astype(np.float32)
        return self

    def transform(self, x: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        z = (np.asarray(x, np.float32) - self.mean_) / self.std_
        return z if mask is None else z * mask[..., None]

    def state(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean_, "std": self.std_}

    @classmethod
    def from_state(cls, state: dict[str, np.ndarray]) -> Normalizer:
        norm = cls()
        norm.mean_ = np.asarray(state["mean"], np.float32)
        norm.std_ = np.asarray(state["std"], np.float32)
        return norm
