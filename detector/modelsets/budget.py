"""Per-model training budgets of a model set: what each model is given beyond the set's common settings.

A set's models need different budgets: a network of normal behaviour learnt from clean data only (the
``likelihood``) gains from more clean episodes and epochs than the supervised models, and a model that keeps
its training data (KNN) or grows with it (the Random Forest) must be held to the set's size budget. A
``ModelBudget`` names, for one model:

- ``epochs``: its training epochs (models with ``has_epochs``; None: the set's ``FitConfig.epochs``);
- ``clean_episodes``: how many clean training episodes it learns from, the first ones in episode order
  (None: every one the training data holds); its attacked episodes are never cut;
- ``params``: constructor parameters of its class beyond the budget (the forest's ``trees`` / ``depth``,
  KNN's ``memory``, the likelihood's ``hidden``; they override ``epochs`` and ``FitConfig.hidden``), checked
  by the class's parameter rules at fit.

The set's manifest records every budget (``budgets``), so a set says what each model was given.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from marlguard.streams.errors import UsageError

RESERVED = ("env", "window", "seed", "policy", "team_id", "execution")  # set by the fit, not by a budget


@dataclass
class ModelBudget:
    epochs: int | None = None  # None: FitConfig.epochs
    clean_episodes: int | None = None  # None: every clean training episode
    params: dict = field(default_factory=dict)  # further constructor parameters of the model's class

    def check(self, name: str) -> None:
        """UsageError (one line naming ``name``) for a budget no fit can honour."""
        for key, value in (("epochs", self.epochs), ("clean_episodes", self.clean_episodes)):
            if value is not None and (not isinstance(value, int) or value < 1):
                raise UsageError(f"budget of {name}: {key} must be a positive integer, not {value!r}")
        reserved = sorted(set(self.params) & set(RESERVED))
        if reserved:
            raise UsageError(f"budget of {name}: {', '.join(reserved)} are set by the fit, not by a budget's params")

    def record(self) -> dict:
        """The budget as the manifest records it (JSON)."""
        return asdict(self)


def clean_rows_within(episode: np.ndarray, clean: np.ndarray, budget: ModelBudget) -> np.ndarray:
    """Boolean rows a model with ``budget`` learns from: every attacked row, and the clean rows of the first
    ``budget.clean_episodes`` clean episodes (by episode id; all of them when None or more than there are)."""
    keep = np.ones(len(episode), bool)
    if budget.clean_episodes is None:
        return keep
    ids = np.unique(episode[clean])
    if budget.clean_episodes >= len(ids):
        return keep
    return ~clean | np.isin(episode, ids[:budget.clean_episodes])
