"""The action-only baseline: the leak check of the attacks.

It learns p(overridden | window of the compromised agent's executed action vectors) from labelled clean
and attacked windows, and sees nothing else (no observation, no other agent). Overrides emitted in the
policy's own format should leave it near chance (AUROC ~ 0.5); a high score means the attack gives itself
away by the form of its actions, not by what they do.
"""

from __future__ import annotations

import numpy as np
from sklearn.ensemble import RandomForestClassifier

from marlguard.detector.models.params import Interval, positive_int
from marlguard.detector.models.sklearn_base import FlatSklearn
from marlguard.streams.envspec import ACTION_DIM, GOOD, env_spec
from marlguard.streams.errors import UsageError


def default_agent(env: str) -> int:
    """The agent attacks compromise by default: the first good agent (0 in spread, 1 in deception)."""
    return next(i for i, r in enumerate(env_spec(env).roles) if r == GOOD)


class ActionOnly(FlatSklearn):
    name = "action_only"
    param_rules = {"agent": Interval(int, -1), "trees": positive_int()}  # agent -1: the default_agent
    _xfail_checks = {"check_above_chance": "the leak check: near chance unless its history carries a legitimate "
                                           "signal (action frequencies, timing); no bound either way"}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, agent: int = -1, trees: int = 40):
        super().__init__(env, window, seed)
        self.agent, self.trees = agent, trees

    def _check_params(self) -> None:
        n = env_spec(self.env).n_agents
        if self.agent >= n:
            raise UsageError(f"{self.name}: parameter agent={self.agent!r} must be -1 or an agent of {self.env} (0..{n - 1})")

    def _columns(self) -> slice:
        spec = env_spec(self.env)
        m = default_agent(self.env) if self.agent < 0 else self.agent
        start = sum(spec.obs_sizes) + ACTION_DIM * m
        return slice(start, start + ACTION_DIM)

    def _estimator(self):
        return RandomForestClassifier(self.trees, max_depth=12, min_samples_leaf=4, n_jobs=1, random_state=self.seed)

    def _fit(self, x, mask, y, clean) -> None:
        super()._fit(np.ascontiguousarray(x[..., self._columns()]), mask, y, clean)

    def _score(self, x, mask) -> np.ndarray:
        return super()._score(np.ascontiguousarray(x[..., self._columns()]), mask)
