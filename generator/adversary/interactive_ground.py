"""Interactive black-box training ground of the adversarial policy: the real environment, played as agent m.

The attacker has taken over agent m of a deployed team and learns by playing it (the query access of
black-box adversarial-policy attacks): it sees what agent m sees, its observations and the reward agent m
itself receives, and nothing of the team's policy or of the world's state. Where the attack fires, agent m
executes the adversary's override instead of its policy's action, as on the white-box ground; the adversary's
reward is minus agent m's own reward,

    r_t = - R_m(s_t, a_t)       (spread: agent m's share of the shared reward and its own collisions;
                                 deception: the good agents' shared reward)

and the ranking the policy orders the primitives by is the attacker's replica pi_m (``BlackBoxModels.probs``
over agent m's observation window), never the true pi_m. The team itself runs as deployed: each agent,
agent m included where the attack does not fire, executes its own policy under the run's execution mode.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.adversary.white_ground import WhiteBoxGround
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION


class InteractiveGround(WhiteBoxGround):
    """``reset(n, rng)``, ``view()`` -> (observations, the replica's pi_m, agent m's executed action),
    ``step(override, fire)`` -> minus agent m's own reward (n,)."""

    setting = "black"

    def __init__(self, team, models, m: int, episode_len: int = 25, execution: str = DEFAULT_EXECUTION):
        super().__init__(team, m, episode_len, execution)
        self.models = models.set_compromised(m)

    def reset(self, n: int, rng: np.random.Generator) -> None:
        super().reset(n, rng)
        self.t = 0
        self.models.begin(n)

    def view(self) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        obs, _, executed_m = super().view()  # the true pi_m is what the team runs on; the attacker never reads it
        return obs, self.models.probs(self.t, obs[self.m]), executed_m

    def step(self, override: np.ndarray, fire: np.ndarray) -> np.ndarray:
        rewards = self.advance(override, fire)
        self.t += 1
        return -rewards[:, self.m]
