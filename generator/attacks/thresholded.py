"""Attacks that fire where a per-step score exceeds a threshold calibrated for the requested rate.

    fire_t = score(o_t) > b(rate)

b(rate) comes from the attack's closed-loop calibration table (``calibration.py``) for the team being
attacked and the run's execution mode, interpolated between grid rates; rate 0 never fires (b = +inf) and rate 1 always does (b = -inf).
An explicit ``threshold`` overrides the table (the calibration itself runs attacks that way).
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import Attack, StepView
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION


class Thresholded(Attack):
    """Base of the timed, counterfactual and stealthy attacks: subclasses implement ``score``."""

    random = False  # deterministic given the world: no per-episode stream needed
    needs_threshold_table = True
    capped = False  # True where some steps can never fire, so rate 1 also needs the table

    def __init__(self, rate: float = 0.0, setting: str = "white", compromised: int | None = None,
                 threshold: float | None = None):
        super().__init__(rate, setting, compromised)
        self.threshold = threshold
        self.trace_: list[np.ndarray] | None = None  # scores of every step, when a calibration records them
        self._cached: tuple[tuple, float] | None = None  # ((env, agent, team id, execution), b) of the last read

    def score(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        """(score (B,) float, proposed override (B, 5) float32 for agent m)."""
        raise NotImplementedError

    def resolve_threshold(self, team_id: str) -> float:
        """b for this rate: explicit, the rate's trivial bound, or the shipped table of ``team_id``."""
        if self.threshold is not None:
            return float(self.threshold)
        if self.rate == 1.0 and not self.capped:
            return -np.inf
        from marlguard.generator.attacks.calibration import (
            load_table,  # lazy: the table is read once per attack
        )

        key = (self.spec_.name, self.m_, team_id, self.execution_)
        if self._cached is None or self._cached[0] != key:
            table = load_table(self.spec_.name, self.name, self.setting, self.m_, team_id, execution=self.execution_)
            self._cached = (key, table.threshold(self.rate))
        return self._cached[1]

    def ready(self, team, execution: str = DEFAULT_EXECUTION) -> Thresholded:
        """Checks before a run under ``execution`` that this attack has a threshold for ``team`` (a one-line
        error otherwise, e.g. no table for a custom team or for this execution mode); returns self."""
        super().ready(team, execution)
        if self.rate > 0.0 or self.threshold is not None:
            self.resolve_threshold(team.team_id)
        return self

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        b = view.executed.shape[0]
        if self.rate == 0.0 and self.threshold is None:  # clean by definition; skip the scoring work
            return np.zeros(b, dtype=bool), view.executed[:, self.m_].copy()
        s, override = self.score(view)
        if self.trace_ is not None:
            self.trace_.append(s)
        return s > self.resolve_threshold(view.team_id), override
