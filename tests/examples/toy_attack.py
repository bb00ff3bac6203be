"""A toy attack, written as a third party would write one: this file only, registered by whoever uses it
(``ATTACKS[Mirror.name] = Mirror``); marlguard does not register it."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import Attack, StepView
from marlguard.generator.attacks.check_params import CheckParams
from marlguard.generator.attacks.override import by_order


class Mirror(Attack):
    """Overrides agent m at each step with probability p, mirroring the ranks of its own executed vector:

        fire_t ~ Bernoulli(p),   override_t = by_order(a_t^m, argsort(a_t^m))   (ascending)

    the primitive with the smallest executed value gets the largest value, and so on: the policy's own
    values, so the override keeps its format. It reads nothing but the action about to run, so the same
    rule is its white-box and its black-box variant, and it needs no table, world or replica.
    """

    name = "mirror"
    settings = ("white", "black")
    check_params = CheckParams(episodes=400, tolerance=0.03, short_episodes=20, zero_episodes=10)

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        fire = np.array([rng.random() < self.rate for rng in self.rngs_], dtype=bool)
        executed = view.executed[:, self.m_]
        return fire, by_order(executed, np.argsort(executed, axis=-1, kind="stable"))
