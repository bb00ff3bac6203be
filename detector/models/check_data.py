"""The data the conformance checks fit and score: training windows (clean + attacked) and held-out test ones.

Pass real windows (:meth:`CheckData.from_windows`, e.g. of datasets made by ``marlguard generate``), or use
:func:`synthetic_data`, a world made for the checks in which overrides are obvious: each agent i observes
o_t^i ~ N(0, I) (its first four features; the others zero) and executes the one-hot move of its largest feature,

    a_t^i = e_k,   k = 1 + argmax_{k < 4} o_{t,k}^i      (never the no-op e_0),

and in attacked episodes the compromised agent (the first good one) executes instead, with probability
``rate`` at each step, the no-op e_0 (the override label y). An obvious case on purpose: every family (trees,
kernels, networks, regressions, densities) should score overrides higher; how well a model detects real
attacks is for real data to show.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marlguard.detector.features import DEFAULT_WINDOW, episode_windows, step_features
from marlguard.streams.envspec import ACTION_DIM, env_spec


@dataclass
class CheckData:
    """``x`` (R, W, D), ``mask`` (R, W), ``y`` overridden at t, ``clean`` rows of clean episodes: what
    ``fit`` learns from; ``test_*``: held-out attacked windows that are scored."""

    env: str
    x: np.ndarray
    mask: np.ndarray
    y: np.ndarray
    clean: np.ndarray
    test_x: np.ndarray
    test_mask: np.ndarray
    test_y: np.ndarray

    @classmethod
    def from_windows(cls, env: str, clean, attacked, test) -> CheckData:
        """From windows (anything with ``x``, ``mask``, ``y``) of clean and attacked training episodes and
        of attacked test episodes."""
        return cls(env, np.concatenate([clean.x, attacked.x]), np.concatenate([clean.mask, attacked.mask]),
                   np.concatenate([clean.y, attacked.y]).astype(bool),
                   np.concatenate([np.ones(len(clean.x), bool), np.zeros(len(attacked.x), bool)]),
                   test.x, test.mask, np.asarray(test.y, bool))

    @property
    def clean_x(self) -> np.ndarray:
        return self.x[self.clean]

    @property
    def clean_mask(self) -> np.ndarray:
        return self.mask[self.clean]


MOVES = ACTION_DIM - 1  # the actions but the no-op


@dataclass
class _Windows:
    x: np.ndarray
    mask: np.ndarray
    y: np.ndarray


def _episodes(env: str, n: int, rate: float, rng: np.random.Generator, length: int, window: int) -> _Windows:
    spec = env_spec(env)
    compromised = spec.good_agents[0]
    xs, masks, ys = [], [], []
    for _ in range(n):
        obs = [np.zeros((length, size), np.float32) for size in spec.obs_sizes]
        for o in obs:
            o[:, :MOVES] = rng.normal(size=(length, MOVES))
        choice = np.stack([1 + o[:, :MOVES].argmax(axis=1) for o in obs], axis=1)  # (T, N)
        y = rng.random(length) < rate
        choice[y, compromised] = 0
        actions = np.eye(ACTION_DIM, dtype=np.float32)[choice]  # (T, N, 5)
        x, mask = episode_windows(step_features(obs, actions), window)
        xs.append(x)
        masks.append(mask)
        ys.append(y)
    return _Windows(np.concatenate(xs), np.concatenate(masks), np.concatenate(ys))


def synthetic_data(env: str = "spread", episodes: int = 60, rate: float = 0.5, seed: int = 0,
                   length: int = 25, window: int = DEFAULT_WINDOW) -> CheckData:
    """``episodes`` clean and as many attacked training episodes, and as many attacked test episodes."""
    rng = np.random.default_rng(seed)
    parts = [_episodes(env, episodes, r, rng, length, window) for r in (0.0, rate, rate)]
    return CheckData.from_windows(env, *parts)
