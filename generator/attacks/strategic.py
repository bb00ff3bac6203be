"""The strategically-timed attack (paper section 4.3.3, after Lin et al. 2019)."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import StepView
from marlguard.generator.attacks.override import least_preferred
from marlguard.generator.attacks.thresholded import Thresholded


class StrategicallyTimed(Thresholded):
    """Overrides agent m only where it strongly prefers one action:

        c(o_t) = max_a pi_m(a|o_t) - min_a pi_m(a|o_t)      on the softmax itself, never on a sample
        fire_t  iff  c(o_t) > b,    override_t = least_preferred(a_t^m, pi_m(.|o_t))

    b is calibrated in closed loop so the realised rate equals the requested one. White-box reads the true
    pi_m; black-box its behavioural-cloning replica (``use_replica``), both through ``self.pi``.
    """

    name = "timed"
    settings = ("white", "black")
    colour = "tab:orange"
    timing = "policy confidence max pi - min pi above a calibrated threshold"
    ranking = {"white": "reverse of the true pi", "black": "reverse of the replica's pi"}
    override_shape = "re-ranked values (the executed vector's values re-assigned by the ranking)"

    def score(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        p = self.pi(view)
        c = p.max(axis=-1) - p.min(axis=-1)
        return c, least_preferred(view.executed[:, self.m_], p)
