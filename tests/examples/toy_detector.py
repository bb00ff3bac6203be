"""A toy detector, written as a third party would: one file, the protocol's four methods, registered in one
line by whoever uses it (``REGISTRY[ToyRidge.name] = ToyRidge``); it is not registered by default.

It fits, for every agent i, a ridge regression of the agent's executed action on its observation at t,

    W_i = argmin_W  sum_t || a_t^i - W [o_t^i; 1] ||^2 + ridge ||W||^2      (clean training windows only),

and scores a window by the worst-explained agent,  s_t = max_i || a_t^i - W_i [o_t^i; 1] ||^2,  blaming
argmax_i over the good agents (nobody on a tie). A batch cousin of ``online_linear``, in numpy alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from marlguard.detector.models.base import Detector
from marlguard.detector.models.blame import blame
from marlguard.detector.models.params import Interval
from marlguard.streams.envspec import ACTION_DIM


class ToyRidge(Detector):
    name = "toy_ridge"
    attributes_agent = True
    param_rules = {"ridge": Interval(float, 0.0)}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, ridge: float = 1.0):
        super().__init__(env, window, seed)
        self.ridge = ridge

    def _blocks(self, x: np.ndarray):
        """Per agent: (R, |o_i| + 1) observation rows with a bias column, (R, 5) executed actions at t."""
        last = np.asarray(x, np.float64)[:, -1]
        edges = np.cumsum((0, *self.spec_.obs_sizes))
        for i in range(self.spec_.n_agents):
            obs = np.concatenate([last[:, edges[i]:edges[i + 1]], np.ones((len(last), 1))], axis=1)
            yield obs, last[:, edges[-1] + ACTION_DIM * i: edges[-1] + ACTION_DIM * (i + 1)]

    def _fit(self, x, mask, y, clean) -> None:
        self.weights_ = [np.linalg.solve(o.T @ o + self.ridge * np.eye(o.shape[1]), o.T @ a)
                         for o, a in self._blocks(x[clean])]

    def errors(self, x) -> np.ndarray:
        """(R, N) squared error of every agent's action against its regression."""
        return np.stack([((a - o @ w) ** 2).sum(axis=1)
                         for (o, a), w in zip(self._blocks(x), self.weights_, strict=True)], axis=1)

    def _score(self, x, mask) -> np.ndarray:
        return self.errors(x).max(axis=1)

    def score_and_attribute(self, x, mask):
        self._check_fitted()
        e = self.errors(x)
        good = list(self.spec_.good_agents)
        return e.max(axis=1), blame(e[:, good], good)

    def _arrays(self) -> dict[str, np.ndarray]:
        return {f"w{i}": w for i, w in enumerate(self.weights_)}

    def _restore(self, arrays: dict[str, np.ndarray], folder: Path) -> None:
        self.weights_ = [arrays[f"w{i}"] for i in range(self.spec_.n_agents)]
