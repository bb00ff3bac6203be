"""White-box training ground of the adversarial policy: the true world and the true team, the true reward.

B twin worlds run the frozen team; where the attack fires, agent m executes the adversary's override
instead of its policy's action. The adversary's reward is the negative team reward of each step,

    r_t = - R_team(s_t, a_t)     (spread: mean of the agents' rewards; deception: sum over good agents)

so maximising it minimises the team return the sweeps report. Under sampled execution every agent executes
a one-hot draw from its policy (``rollout.execution.sample``), from a stream the ground seeds at each reset.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.envs.twin import Twin
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, check_execution, sample
from marlguard.streams.envspec import env_spec


class WhiteBoxGround:
    """``reset(n, rng)``, ``view()`` -> (observations, pi_m, agent m's executed action), ``step(override, fire)``
    -> the adversary's reward (n,)."""

    setting = "white"

    def __init__(self, team, m: int, episode_len: int = 25, execution: str = DEFAULT_EXECUTION):
        self.team, self.m, self.episode_len = team, int(m), int(episode_len)
        self.sampled = check_execution(execution) == "sampled"
        self.spec = env_spec(team.env)
        self.obs_sizes = tuple(self.spec.obs_sizes)
        self.good = list(self.spec.good_agents)

    def reset(self, n: int, rng: np.random.Generator) -> None:
        self.twin = Twin(self.spec.name, n_worlds=n, episode_len=self.episode_len, continuous=True)
        self.obs = self.twin.reset(rng)
        self.executed = None
        self.draws = np.random.default_rng(rng.integers(2**63)) if self.sampled else None

    def view(self) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        probs, executed = self.team.policy(self.obs)
        if self.sampled:
            executed = sample(probs, self.draws.random(probs.shape[:2]))
        self.executed = np.array(executed, dtype=np.float32)
        return self.obs, probs[:, self.m], self.executed[:, self.m].copy()

    def step(self, override: np.ndarray, fire: np.ndarray) -> np.ndarray:
        rewards = self.advance(override, fire)
        team = rewards.mean(axis=1) if self.spec.name == "spread" else rewards[:, self.good].sum(axis=1)
        return -team

    def advance(self, override: np.ndarray, fire: np.ndarray) -> np.ndarray:
        """Executes the step, agent m's override where ``fire``; every agent's reward (B, N)."""
        self.executed[fire, self.m] = override[fire]
        self.obs, rewards = self.twin.step(self.executed)
        return rewards
