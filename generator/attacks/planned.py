"""The human-planned attack of physical deception (paper section 5.2.1, Table 2)."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import Attack, StepView
from marlguard.generator.attacks.override import rerank
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION


class Planned(Attack):
    """The compromised good agent abandons its decoy and heads for the target, leaking it to the adversary:

        d_t = (target - p_m)  = the first two values of o_t^m (the good agents see the target's relative position)
        preference over (no-op, -x, +x, -y, +y) = (0, -d_x, +d_x, -d_y, +d_y)
        plan_t = rerank(a_t^m, preference)   (the policy's own values, the largest on the direction to the target)

    How ``rate`` applies: Table 2 reports the plan against no attack, per episode length, with no rate: the
    plan is an episode-long takeover. So rate r is the share of the episode the plan runs, from its start:
    with n = floor(r T) + Bernoulli(frac(r T)) (drawn per episode, so E[n] = r T), the plan fires at the
    first n steps where its action differs from the policy's own; truth marks exactly those steps (rate 1:
    every step where it differs, which is the paper's attack). It reads only o^m and m's generated action,
    so it needs no model of the policy.
    """

    name = "planned"
    settings = ("white",)
    envs = ("deception",)
    colour = "tab:purple"
    timing = "the episode's first rate x T steps where the plan differs"
    ranking = {"white": "direction to the target (no model of the policy)"}
    override_shape = "re-ranked values (the executed vector's values re-assigned by the ranking)"

    def begin(self, spec, seeds, episode_len: int = 25, execution: str = DEFAULT_EXECUTION) -> None:
        super().begin(spec, seeds, episode_len, execution)
        whole = self.rate * episode_len
        extra = np.array([rng.random() < whole - np.floor(whole) for rng in self.rngs_], dtype=bool)
        self.budget_ = np.floor(whole).astype(int) + extra
        self.spent_ = np.zeros(len(seeds), dtype=int)

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        m = self.m_
        d = view.obs[m][:, 0:2].astype(np.float64)
        preference = np.stack([np.zeros(len(d)), -d[:, 0], d[:, 0], -d[:, 1], d[:, 1]], axis=1)
        plan = rerank(view.executed[:, m], preference)
        fire = np.any(plan != view.executed[:, m], axis=-1) & (self.spent_ < self.budget_)
        self.spent_ += fire
        return fire, plan
