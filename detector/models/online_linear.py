"""An online model of normal behaviour: river linear regressions of each agent's action on its observation.

For every agent i and action component k, river's ``LinearRegression`` (plain SGD, constant learning rate)
learns  a_{t,k}^i ~ w_ik . z(o_t^i) + b_ik  from clean training episodes, then online from windows the
detector judged normal (``learn_normal``, in the order given); flagged data never teaches it. z standardises
the observation with a mean and deviation fitted offline on clean data and frozen (an online scaler could be
dragged by an attacker). Its score is the largest squared error over agents,

    s_t = max_i || a_t^i - (W_i z(o_t^i) + b_i) ||^2,     attributed agent = argmax_i over good agents (none on a tie),

so it is a small, linear cousin of the predictive LSTM that keeps learning while it runs. Scoring reads the
regressions' weights into matrices (one matmul per agent); saving stores those weights, not a pickle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from river import linear_model, optim

from marlguard.detector.models.base import Detector
from marlguard.detector.models.blame import blame
from marlguard.detector.models.params import positive_int, positive_real
from marlguard.streams.envspec import ACTION_DIM


class OnlineLinear(Detector):
    name = "online_linear"
    attributes_agent = True
    learns_online = True
    # has_epochs stays False: ``epochs`` counts passes of online SGD over the clean data (default 1), not
    # the networks' training budget that FitConfig.epochs (--epochs) sets.
    param_rules = {"lr": positive_real(), "epochs": positive_int()}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, lr: float = 0.01, epochs: int = 1):
        super().__init__(env, window, seed)
        self.lr, self.epochs = lr, epochs

    @classmethod
    def _test_params(cls) -> dict:
        return {"epochs": 12}  # more passes over the checks' small data

    def _cuts(self) -> list[tuple[int, int]]:
        edges = np.cumsum((0, *self.spec_.obs_sizes))
        return list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))

    def _fit(self, x, mask, y, clean) -> None:
        last = x[clean][:, -1]
        n_obs = sum(self.spec_.obs_sizes)
        self.mean_ = last[:, :n_obs].mean(axis=0)
        self.std_ = np.maximum(last[:, :n_obs].std(axis=0), 1e-6).astype(np.float32)
        self.models_ = [[linear_model.LinearRegression(optimizer=optim.SGD(self.lr), intercept_lr=self.lr)
                         for _ in range(ACTION_DIM)] for _ in self.spec_.obs_sizes]
        order = np.random.default_rng(self.seed).permutation(int(clean.sum()))
        for _ in range(self.epochs):
            self.learn_normal(x[clean][order])

    def learn_normal(self, x: np.ndarray) -> None:
        """Learns windows judged normal (their last step), in the order given."""
        self._check_fitted()
        rows = np.asarray(x, np.float32)[:, -1]
        n_obs = sum(self.spec_.obs_sizes)
        z = (rows[:, :n_obs] - self.mean_) / self.std_
        for i, (a, b) in enumerate(self._cuts()):
            feats = [dict(enumerate(r)) for r in z[:, a:b].astype(np.float64).tolist()]
            targets = rows[:, n_obs + ACTION_DIM * i : n_obs + ACTION_DIM * (i + 1)].astype(np.float64)
            for k, model in enumerate(self.models_[i]):
                for f, target in zip(feats, targets[:, k].tolist(), strict=True):
                    model.learn_one(f, target)
        self._read_weights()

    def _read_weights(self) -> None:
        self.weights_ = [np.array([[m._weights.get(j, 0.0) for j in range(b - a)] for m in models])
                         for models, (a, b) in zip(self.models_, self._cuts(), strict=True)]
        self.intercepts_ = np.array([[m.intercept for m in models] for models in self.models_])

    def errors(self, x, mask) -> np.ndarray:
        """(R, N) squared error of every agent's executed action against its regression."""
        rows = np.asarray(x, np.float64)[:, -1]
        n_obs = sum(self.spec_.obs_sizes)
        z = (rows[:, :n_obs] - self.mean_) / self.std_
        out = np.empty((len(rows), len(self.weights_)))
        for i, (a, b) in enumerate(self._cuts()):
            pred = z[:, a:b] @ self.weights_[i].T + self.intercepts_[i]
            out[:, i] = ((rows[:, n_obs + ACTION_DIM * i : n_obs + ACTION_DIM * (i + 1)] - pred) ** 2).sum(axis=1)
        return out

    def _score(self, x, mask) -> np.ndarray:
        return self.errors(x, mask).max(axis=1)

    def score_and_attribute(self, x, mask) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        e = self.errors(x, mask)
        good = list(self.spec_.good_agents)
        return e.max(axis=1), blame(e[:, good], good)

    def _arrays(self):
        out = {"mean": self.mean_, "std": self.std_, "intercepts": self.intercepts_}
        out.update({f"weights_{i}": w for i, w in enumerate(self.weights_)})
        return out

    def set_online_rate(self, lr: float) -> bool:
        """The regressions continue from their current weights with SGD step ``lr`` (the ``lr`` parameter
        too, so a save records it): the step of online learning may differ from the fit's."""
        self._check_fitted()
        self.set_params(lr=lr)
        self._validate_params()
        self._restore(self._arrays(), Path())
        return True

    def _restore(self, arrays, folder: Path) -> None:
        self.mean_, self.std_, self.intercepts_ = arrays["mean"], arrays["std"], arrays["intercepts"]
        self.weights_ = [arrays[f"weights_{i}"] for i in range(len(self.spec_.obs_sizes))]
        # the regressions resume from the saved weights, so learn_normal after a load continues the same fit
        self.models_ = [[linear_model.LinearRegression(optimizer=optim.SGD(self.lr), intercept_lr=self.lr,
                                                       intercept_init=float(self.intercepts_[i][k]))
                         for k in range(ACTION_DIM)] for i in range(len(self.weights_))]
        for i, models in enumerate(self.models_):
            for k, model in enumerate(models):
                for j, w in enumerate(self.weights_[i][k].tolist()):
                    model._weights[j] = w
