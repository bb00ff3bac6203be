"""The black-box oracle's imagination: rollout planning in worlds built from agent m's own observations.

What each agent of mpe2 simple_adversary (deception) observes (``envs.twin_scenarios.Deception.observe``,
mpe2's ``observation``), positions p, landmarks l_k, target landmark g, adversary 0, good agents 1..G:

    good agent i:   [g - p_i, (l_k - p_i) for each k, (p_j - p_i) for j != i in agent order]   (10 values)
    adversary 0:    [(l_k - p_0) for each k, (p_j - p_0) for j != 0 in agent order]          (8 values)

No velocity is observed by anyone. A good agent m therefore sees every relative position of the world, and
in m's frame (p_m = 0) every other agent's observation is a function of m's own (``derive``): the teammate
and the adversary see nothing m cannot compute. Velocities enter only through consecutive observations.

The joint observation s_t = (o_t^0, ..., o_t^N) of the imagined worlds is rolled on by the attacker's learned
linear law of observation changes (``blackbox.action_effect``, fitted on reconnaissance; exact for this
physics, where agents do not collide):

    s_{s+1} = s_s + A (s_s - s_{s-1}) + sum_i E_i a_{s-1}^i + c        (s_1 = s_0: agents start at rest)

so a_s moves positions from s_{s+2} on. At the decision step t the attacker knows s_t, s_{t-1} and its own
a_{t-1}^m; the others' a_{t-1}^j and a_s^j (s >= t) are one-hot draws from their replicas pi^_j (the
behavioural-cloning models of ``blackbox.replica``, reading windows of real then imagined observations),
by uniforms common to the five branches (common random numbers), and agent m plays its branch c at t, then
its base rule (``rollout_plan``: "repeat" holds c; with rate < 1 its replica's own draw otherwise). Then

    Q^(c) = (1/K) sum_k sum_{s=t..T-1} R^(s^{c,k}_{s+1}),   R^(s) = G (d_0 - min_{i good} d_i),  d_i = |g - p_i|

from m's part of s alone (the reward definition is public: the good agents' shaped rewards, summed). Nothing
here reads the true policy, the team, the world or any observation but agent m's.
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.rollout_plan import N_PRIMITIVES, one_hot, plan_values, plans
from marlguard.generator.blackbox.windows import WindowHistory
from marlguard.generator.rollout.execution import sample
from marlguard.streams.envspec import GOOD
from marlguard.streams.errors import UsageError


class DeceptionFrame:
    """Deception's observation layouts seen from good agent ``m``: the derivation of every agent's observation
    and the team reward from ``o^m`` (module doc)."""

    def __init__(self, spec, m: int):
        if spec.name != "deception" or spec.roles[m] != GOOD:
            raise UsageError(f"the black-box oracle imagines deception from a good agent's observations "
                             f"(got {spec.name}, agent {m})")
        self.spec, self.m, self.n = spec, int(m), spec.n_agents
        self.n_lm = spec.n_landmarks
        self.others = [[j for j in range(self.n) if j != i] for i in range(self.n)]
        self.good = list(spec.good_agents)

    def positions(self, o_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(goal (B, 2), landmarks (B, L, 2), agents (B, N, 2)) in m's frame (p_m = 0)."""
        b, lm_end = len(o_m), 2 + 2 * self.n_lm
        pos = np.zeros((b, self.n, 2), np.float64)
        pos[:, self.others[self.m]] = o_m[:, lm_end:].reshape(b, self.n - 1, 2)
        return o_m[:, :2].astype(np.float64), o_m[:, 2:lm_end].reshape(b, self.n_lm, 2).astype(np.float64), pos

    def derive(self, o_m: np.ndarray) -> list[np.ndarray]:
        """Every agent's observation (B, obs_i) float32 from m's (B, obs_m)."""
        goal, lms, pos = self.positions(o_m)
        b, out = len(o_m), []
        for i in range(self.n):
            parts = [] if i not in self.good else [goal - pos[:, i]]
            parts += [(lms - pos[:, i, None]).reshape(b, -1), (pos[:, self.others[i]] - pos[:, i, None]).reshape(b, -1)]
            out.append(np.concatenate(parts, axis=1).astype(np.float32))
        return out

    def reward(self, o_m: np.ndarray) -> np.ndarray:
        """(B,) R^ = G (d_0 - min_{i good} d_i) of the step whose after-state m observes as ``o_m``."""
        goal, _, pos = self.positions(o_m)
        d = np.linalg.norm(pos - goal[:, None], axis=-1)
        adv = [i for i in range(self.n) if i not in self.good]
        return len(self.good) * (d[:, adv].sum(axis=1) - d[:, self.good].min(axis=1))


class Imagination:
    """The attacker's memory of B episodes (its derived joint observations, its own executed actions and the
    replicas' pi^ of the last step) and the imagined branch values it plans with."""

    def __init__(self, frame: DeceptionFrame, models, effect, policy=None):
        if effect is None:
            raise UsageError("the black-box oracle needs black-box models carrying the learned action effect "
                             "(`python -m marlguard.tools.commands.fit_action_effect`)")
        self.frame, self.models, self.effect = frame, models, effect
        self.sizes = tuple(models.spec.obs_sizes)
        self.cuts = np.cumsum(self.sizes)[:-1]
        self.window = models.window
        self.history = WindowHistory(self.sizes, max(self.window, 2))
        self.policy = policy  # None: the replicas; a lab diagnostic may put the true team's probs here (never the attack)

    def begin(self, batch: int) -> None:
        self.history.reset(batch)
        self.last_action = np.zeros((batch, N_PRIMITIVES), np.float32)  # m's executed a_{t-1}
        self.last_pi = np.full((batch, self.frame.n, N_PRIMITIVES), 1.0 / N_PRIMITIVES)  # pi^ at t-1
        self.pi = self.last_pi.copy()

    def observe(self, t: int, o_m: np.ndarray) -> None:
        """Records o_t^m (every agent's observation derived from it) and the replicas' pi^_t."""
        self.last_pi = self.pi
        for i, o in enumerate(self.frame.derive(np.asarray(o_m))):
            self.history.observe(i, t, o)
        self.pi = self._policy(self.history)

    def executed(self, a_m: np.ndarray) -> None:
        """m's executed action of the step just decided (its override where it fired)."""
        self.last_action = np.asarray(a_m, np.float32).copy()

    def _policy(self, history: WindowHistory) -> np.ndarray:
        """pi^_j (B, N, 5) of every agent from its window in ``history`` (or ``policy`` of the newest observations)."""
        if self.policy is not None:
            return self.policy([history.get(j, 1)[0][:, 0] for j in range(self.frame.n)])
        return np.stack(self.models.bc.probs([(j, *history.get(j, self.window)) for j in range(self.frame.n)]), axis=1)

    def joint(self, rows: np.ndarray, back: int) -> np.ndarray:
        """(|rows|, J) s_{t-back} of the worlds ``rows`` (float64; s_{t-1} = s_t at an episode's first step)."""
        if back == 0:
            return np.concatenate([self.history.get(i, 1)[0][rows, 0] for i in range(self.frame.n)], 1).astype(np.float64)
        return np.concatenate([self.history.previous(i)[rows] for i in range(self.frame.n)], 1).astype(np.float64)

    def law(self, s: np.ndarray, s_prev: np.ndarray, a: np.ndarray) -> np.ndarray:
        """s_{s+1} = s_s + A (s_s - s_{s-1}) + sum_i E_i a_{s-1}^i + c for actions ``a`` (W, N, 5) of s - 1."""
        e = self.effect
        return s + (s - s_prev) @ e.damping.T + a.reshape(len(a), -1) @ e.effect.reshape(-1, e.effect.shape[-1]) + e.bias

    def branch_values(self, t: int, rows: np.ndarray, rule, u: np.ndarray, end: int, rate: float = 1.0,
                      depth: int = 1) -> np.ndarray:
        """(5, |rows|) Q^(c) (module doc) of the worlds ``rows`` at step t; ``rule(pi^_m, branch)`` m's base primitive; ``u`` (K, |rows|, end - t + 1, N + 1) the
        uniforms: step 0 draws the others' a_{t-1}, step 1 + s' the actions of step t + s' (column N: whether
        m's rule plays)."""
        k, b = u.shape[:2]
        plan = plans(depth)
        p, n, m = len(plan), self.frame.n, self.frame.m
        tile = lambda x: np.tile(x, (p * k,) + (1,) * (np.ndim(x) - 1))  # noqa: E731 - world = (plan*K + k)*B + b
        uu = np.tile(u.reshape(k * b, -1, u.shape[-1]), (p, 1, 1))
        steps = np.repeat(plan, k * b, axis=0)
        hist = WindowHistory(self.sizes, max(self.window, 2))
        hist.reset(p * k * b)
        for i in range(n):
            hist.buf[i][:], hist.valid[i][:] = tile(self.history.buf[i][rows]), tile(self.history.valid[i][rows])
            hist.last[i] = t
        s, s_prev = tile(self.joint(rows, 0)), tile(self.joint(rows, 1))
        if t == 0:
            nxt = s.copy()  # agents start at rest
        else:
            prev = sample(tile(self.last_pi[rows]), uu[:, 0, :n])
            prev[:, m] = tile(self.last_action[rows])
            nxt = self.law(s, s_prev, prev)
        pi, total = tile(self.pi[rows]), np.zeros(p * k * b)
        for j in range(end - t):
            a = sample(pi, uu[:, 1 + j, :n])
            branch = one_hot(steps[:, 0])
            if j == 0:
                a[:, m] = branch
            else:
                plays = uu[:, 1 + j, n] < rate
                pick = rule(pi[:, m], steps[:, 0])
                if j < depth:
                    pick = np.where(steps[:, j] < 0, pick, steps[:, j])
                a[plays, m] = one_hot(pick)[plays]
            o_next = np.split(nxt, self.cuts, axis=1)
            total += self.frame.reward(o_next[m])
            if j + 1 < end - t:
                for i in range(n):
                    hist.observe(i, t + 1 + j, o_next[i].astype(np.float32))
                pi = self._policy(hist)
                s_prev, s, nxt = s, nxt, self.law(nxt, s, a)
        return plan_values(total.reshape(p, k, b).mean(axis=1), depth)
