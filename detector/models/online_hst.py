"""An online model of normal behaviour: river's Half-Space Trees over the step's feature row.

It learns the density of normal feature rows f_t (every agent's observation and executed action at t),
first from clean training episodes, then online from windows the detector judged normal (``learn_normal``,
called at episode end in episode order, so runs are reproducible); flagged data never teaches it. The
scaler to [0, 1] (what HST expects) is fitted offline on clean training data and frozen, because an online
scaler could be dragged by an attacker. Score = HST's anomaly score (high = rarely visited region).

Saved safely without pickle: HST's state depends only on the tree seed and the rows of its last complete
and current window (masses pivot every ``window_size`` rows), so those rows are saved and replayed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from river import anomaly

from marlguard.detector.models.base import Detector
from marlguard.detector.models.params import positive_int


class OnlineHST(Detector):
    name = "online_hst"
    learns_online = True
    param_rules = {"trees": positive_int(), "height": positive_int(), "window_size": positive_int()}
    _xfail_checks = {"check_above_chance": "models the density of single feature rows: AUROC 0.51-0.52 on the "
                                           "conformance data, a known weakness (detector/RESULTS.md)"}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, trees: int = 10, height: int = 8,
                 window_size: int = 250):
        super().__init__(env, window, seed)
        self.trees, self.height, self.window_size = trees, height, window_size

    @property
    def steps_read(self) -> int:
        return 1  # the last step's row only

    def _rows(self, x: np.ndarray) -> np.ndarray:
        return np.clip((x[:, -1] - self.lo_) / self.span_, 0.0, 1.0)

    def _new_model(self):
        return anomaly.HalfSpaceTrees(n_trees=self.trees, height=self.height, window_size=self.window_size,
                                      seed=self.seed)

    def _fit(self, x, mask, y, clean) -> None:
        last = x[clean][:, -1]
        self.lo_ = last.min(axis=0)
        self.span_ = np.maximum(last.max(axis=0) - self.lo_, 1e-6)
        self.model_ = self._new_model()
        self.history_ = np.zeros((0, x.shape[-1]), np.float32)
        self.learn_normal(x[clean])

    def learn_normal(self, x: np.ndarray) -> None:
        """Learns windows judged normal (their last step's row), in the order given."""
        self._check_fitted()
        rows = self._rows(np.asarray(x, np.float32))
        for row in rows:
            self.model_.learn_one(dict(enumerate(row.tolist())))
        # keep the rows that determine the state: the last complete window and the current partial one
        self.history_ = np.concatenate([self.history_, rows.astype(np.float32)])
        keep = self.model_.counter + self.window_size
        self.history_ = self.history_[-keep:] if len(self.history_) > keep else self.history_

    def _score(self, x, mask) -> np.ndarray:
        score = self.model_.score_one
        return np.array([score(dict(enumerate(r.tolist()))) for r in self._rows(x)], dtype=np.float64)

    def _arrays(self):
        return {"lo": self.lo_, "span": self.span_, "history": self.history_}

    def _restore(self, arrays, folder: Path) -> None:
        self.lo_, self.span_ = arrays["lo"], arrays["span"]
        self.model_ = self._new_model()
        history = arrays["history"]
        for row in history:
            self.model_.learn_one(dict(enumerate(row.astype(np.float64).tolist())))
        self.history_ = history
