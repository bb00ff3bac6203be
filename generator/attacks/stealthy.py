"""The stealthy attack: counterfactual damage restricted to actions the policy itself finds plausible."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import StepView
from marlguard.generator.attacks.counterfactual import Counterfactual
from marlguard.streams.errors import UsageError

DEFAULT_EPSILON = 0.05
"""pi_m(k|o) >= 0.05: on the shipped teams a second primitive is this plausible at about 36% (spread) and
55% (deception) of clean steps, so the attack has room to act while every override stays an action the
policy could have preferred (a 1-in-20 chance or better)."""


class Stealthy(Counterfactual):
    """Overrides agent m only with actions its policy finds plausible, choosing the most damaging:

        P_t  = { c_k in top_swaps(a_t^m) : pi_m(k | o_t) >= epsilon }   (c_k gives primitive k the top value)
        a*_t = argmax_{c in P_t} KL( p(a^-m_{t+1} | c, s_t) || p(a^-m_{t+1} | a_t^m, s_t) )
        fire_t  iff  P_t is non-empty and KL(a*_t) > b

    pi_m is the true policy (white-box) or the replica (black-box); the KL as in ``Counterfactual``. b is
    calibrated in closed loop; the highest rate reachable is the share of steps with a plausible
    alternative (the calibration table records it and refuses rates above).
    """

    name = "stealthy"
    colour = "tab:red"
    timing = "a plausible swap exists and its teammates' KL is above a calibrated threshold"
    ranking = {"white": "teammates' simulated KL among primitives plausible under the true pi",
               "black": "teammates' learnt-model KL among primitives plausible under the replica's pi"}
    capped = True  # rate 1 is not "always": the table says how far plausible overrides reach
    shifts = False  # its black-box KL stays the transition MLP's (its shipped tables were calibrated on it)

    def __init__(self, rate: float = 0.0, setting: str = "white", compromised: int | None = None,
                 threshold: float | None = None, epsilon: float = DEFAULT_EPSILON):
        super().__init__(rate, setting, compromised, threshold)
        if not 0.0 < epsilon < 1.0:
            raise UsageError(f"stealthy epsilon {epsilon} outside (0, 1)")
        self.epsilon = epsilon

    def allowed(self, view: StepView, differs: np.ndarray) -> np.ndarray:
        return differs & (self.epsilon <= self.pi(view).T)  # (5, B): candidate k is plausible
