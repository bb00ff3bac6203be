"""The counterfactual-reasoning attack (paper section 4.3.1, Eq. 4)."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import StepView
from marlguard.generator.attacks.check_params import CheckParams
from marlguard.generator.attacks.override import top_swaps
from marlguard.generator.attacks.thresholded import Thresholded
from marlguard.generator.attacks.world_kl import simulate_kl


class Counterfactual(Thresholded):
    """Overrides agent m with the action that most changes its teammates' next response:

        a*_t = argmax_{c in C(a_t^m)}  KL( p(a^-m_{t+1} | c, s_t) || p(a^-m_{t+1} | a_t^m, s_t) )
        fire_t  iff  KL(a*_t) > b

    C(a) = ``top_swaps(a)``: the executed vector with its largest value moved to each other primitive (the
    policy's own format). The teammates -m are the other agents of m's role (deception: only the other good
    agent). White-box simulates every candidate on a copy of the world (``world_kl.simulate_kl``, batched
    over worlds and candidates; after the override step the team plays its mean executed action, pi itself
    under sampled execution); black-box asks its learned models, ``replica().counterfactual_kl(t, obs,
    candidates)`` -> (K, B): where they carry a learned action effect (``blackbox.action_effect``: the
    candidates' t+2 observations shifted by E_m (c - a_t^m)), against agent m's executed action, which the
    attacker holds; otherwise against the replica's own action. b is calibrated in closed loop for the
    requested rate.
    """

    name = "counterfactual"
    settings = ("white", "black")
    needs_world = True
    colour = "tab:green"
    timing = "teammates' counterfactual KL above a calibrated threshold"
    ranking = {"white": "teammates' KL simulated on copies of the world",
               "black": "teammates' KL in the attacker's learnt models"}
    override_shape = "top swap (the largest value moved to one primitive)"
    shifts = True  # black-box: use the models' learned action effect where they carry one (the stealthy attack does not)
    # the black-box setting rolls every candidate through the learned models at every step (17-30 s a run)
    check_params = CheckParams(slow_settings=("black",))

    def candidate_kl(self, view: StepView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(candidates (K, B, 5), KL (K, B), allowed (K, B)): the scored candidate overrides."""
        m = self.m_
        cands, differs = top_swaps(view.executed[:, m])
        if self.setting == "white":
            ref = np.argmax(view.executed[:, m], axis=-1)
            kl = simulate_kl(view.world, view.team, view.executed, m, cands, ref, execution=self.execution_)
        else:
            models = self.replica()  # with a learned action effect, against agent m's own executed action
            shifted = self.shifts and models.effect is not None
            kl = np.asarray(models.counterfactual_kl(view.t, view.obs, cands, executed=view.executed[:, m] if shifted
                                                     else None, shifted=shifted), dtype=np.float64)
        return cands, kl, differs

    def allowed(self, view: StepView, differs: np.ndarray) -> np.ndarray:
        """Which candidates may be used: every real change (the stealthy attack narrows this)."""
        return differs

    def score(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        cands, kl, differs = self.candidate_kl(view)
        kl = np.where(self.allowed(view, differs), kl, -np.inf)
        best = np.argmax(kl, axis=0)
        cols = np.arange(kl.shape[1])
        return kl[best, cols], cands[best, cols]
