"""Black-box training ground of the adversarial policy: imagined episodes in the attacker's learned models.

The attacker has no reward, no world and no policy: only its reconnaissance observations and the models
it learned from them (``blackbox.BlackBoxModels``: the behavioural-cloning replicas pi_j and the
transition T). Every episode starts from a real reconnaissance first observation and is imagined twice,
side by side: branch A, where agent m follows the adversary where the attack fires, and branch B, the
clean course, where every agent follows its replica. Both roll on through

    s_{t+1} = T(s_t, s_{t-1}, a_t),   a_t^j = min(1, k pi_j(. | window of o^j))

and the surrogate objective is how far the teammates are pushed off their clean course (teammates: every
other agent in spread, the other good agent in deception, as the counterfactual attack), either in what
they do ("kl") or where they are ("deviation"):

    kl:         r_t = sum_{j in teammates} KL( pi_j(. | o_{<=t+1}^{j,A}) || pi_j(. | o_{<=t+1}^{j,B}) )
    deviation:  r_t = sum_{j in teammates} || x_{t+1}^{j,A} - x_{t+1}^{j,B} ||

with x^j the first landmark's position relative to agent j as j observes it (landmarks do not move, so the
difference is how far j has been displaced from where its clean course takes it).
Under sampled execution a_t^j is instead a one-hot draw from pi_j, the two branches sharing every draw.
No true reward enters; how much this hurts the real team is measured only afterwards, by the sweeps.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.blackbox.replica import kl
from marlguard.generator.blackbox.windows import WindowHistory
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, check_execution, sample
from marlguard.streams.envspec import GOOD

OBJECTIVES = ("kl", "deviation")


def landmark_columns(spec, j: int) -> slice:
    """Where agent j's observation holds the first landmark's relative position (envspec's layouts: spread
    vel 2, pos 2, landmarks...; deception good agents target 2, landmarks...; the adversary landmarks...)."""
    if spec.name == "spread":
        return slice(4, 6)
    return slice(2, 4) if spec.roles[j] == GOOD else slice(0, 2)


class ImaginedGround:
    """``reset(n, rng)``, ``view()``, ``step(override, fire)`` as ``WhiteBoxGround``, in imagination."""

    setting = "black"

    def __init__(self, models, starts: list[np.ndarray], m: int, episode_len: int = 25, objective: str = "kl",
                 execution: str = DEFAULT_EXECUTION):
        self.sampled = check_execution(execution) == "sampled"
        if objective not in OBJECTIVES:
            raise ValueError(f"unknown surrogate objective {objective!r}; known: {', '.join(OBJECTIVES)}")
        self.models, self.m, self.episode_len, self.objective = models, int(m), int(episode_len), objective
        models.set_compromised(m)
        self.obs_sizes = tuple(models.spec.obs_sizes)
        self.n_agents = len(self.obs_sizes)
        self.starts = [np.asarray(s, np.float32) for s in starts]  # first observations (E, obs_i)
        if len({len(s) for s in self.starts}) != 1 or len(self.starts) != self.n_agents:
            raise ValueError("imagined ground: one array of first observations per agent, all of one length")

    def reset(self, n: int, rng: np.random.Generator) -> None:
        pick = rng.integers(0, len(self.starts[0]), size=n)
        self.draws = np.random.default_rng(rng.integers(2**63)) if self.sampled else None
        self.n, self.t = n, 0
        self.history = WindowHistory(self.obs_sizes, max(self.models.window, 2))
        self.history.reset(2 * n)  # rows 0..n-1: branch A (attacked), n..2n-1: branch B (clean)
        for i, s in enumerate(self.starts):
            self.history.observe(i, 0, np.concatenate([s[pick], s[pick]]))
        self.pi = self._policies()

    def _policies(self) -> np.ndarray:
        w = self.models.window
        return np.stack(self.models.bc.probs([(j, *self.history.get(j, w)) for j in range(self.n_agents)]), axis=1)

    def view(self) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        """Branch A's observations, agent m's replica pi_m and its action there."""
        if self.sampled:  # branch A and its clean course B draw alike
            u = self.draws.random((self.n, self.n_agents))
            self.acts = sample(self.pi, np.concatenate([u, u]))
        else:
            self.acts = self.models.codec.encode(self.pi)  # (2n, N, 5)
        obs = [self.history.get(i, 1)[0][: self.n, 0] for i in range(self.n_agents)]
        return obs, self.pi[: self.n, self.m], self.acts[: self.n, self.m].copy()

    def step(self, override: np.ndarray, fire: np.ndarray) -> np.ndarray:
        a = self.acts.copy()
        a[: self.n][fire, self.m] = override[fire]
        s = np.concatenate([self.history.get(i, 1)[0][:, 0] for i in range(self.n_agents)], axis=1)
        s_prev = np.concatenate([self.history.previous(i) for i in range(self.n_agents)], axis=1)
        nxt = self.models.transition.predict(s, s_prev, a)
        self.t += 1
        for i, part in enumerate(self.models.transition.split(nxt)):
            self.history.observe(i, self.t, part)
        self.pi = self._policies()
        mates = list(self.models.teammates)
        if self.objective == "kl":
            return kl(self.pi[: self.n, mates], self.pi[self.n:, mates]).sum(axis=1)
        out = np.zeros(self.n)
        for j in mates:
            x = self.history.get(j, 1)[0][:, 0, landmark_columns(self.models.spec, j)]
            out += np.linalg.norm(x[: self.n] - x[self.n:], axis=1)
        return out
