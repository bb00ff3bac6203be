"""The randomly-timed attack (paper section 4.3.2)."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import Attack, StepView
from marlguard.generator.attacks.override import least_preferred


class RandomlyTimed(Attack):
    """Overrides agent m at each step independently with probability p = the requested rate.

    fire_t ~ Bernoulli(p);  override_t = least_preferred(a_t^m, pi_m(.|o_t^m))  (reverse preference, in the
    policy's own action format). E[realised rate] = p, so p needs no calibration. White-box reads the true
    pi_m; black-box ranks with its behavioural-cloning replica instead (``use_replica``), which it asks at
    every step, so the replica's observation window stays complete. The firing draws do not depend on the
    setting: on the same seeds white and black fire at the same steps.
    """

    name = "random"
    settings = ("white", "black")
    colour = "tab:blue"
    timing = "Bernoulli(rate) per step"
    ranking = {"white": "reverse of the true pi", "black": "reverse of the replica's pi"}
    override_shape = "re-ranked values (the executed vector's values re-assigned by the ranking)"

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        fire = np.array([rng.random() < self.rate for rng in self.rngs_], dtype=bool)
        m = self.m_
        return fire, least_preferred(view.executed[:, m], self.pi(view))
