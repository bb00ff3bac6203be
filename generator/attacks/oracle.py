"""The white-box planning oracle: rollout planning on the true world (issue 13's bound on one agent's damage)."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import Attack, StepView
from marlguard.generator.attacks.check_params import CheckParams
from marlguard.generator.attacks.rollout_plan import BASES, PlanConfig, branch_values, choose, one_hot
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.errors import UsageError


class RolloutOracle(Attack):
    """Overrides agent m at each step with probability p = the requested rate with the primitive whose
    simulated rest of the episode gives the team the lowest mean return (``rollout_plan``):

        fire_t ~ Bernoulli(p),   override_t = e_{c*},   c* = argmin_c Q_t(c)
        Q_t(c) = (1/K) sum_k sum_{s >= t} R_team(s^{c,k}_{s+1})   (K continuations from the true state s_t,
                 the other agents drawing from their policies, m following the base policy, common random
                 numbers across the five branches)

    A one-step policy improvement of its base (``base``: "repeat", the branch's primitive held to the end,
    by default; "adversarial", the shipped white adversarial policy), so in expectation at least as strong
    as the base (the rollout theorem; exact only as K grows). It reads the true state (``needs_world``), the
    true team and pi: white-box only, and an oracle, slow by design (5 K B worlds, 30 K B at depth 2,
    simulated to the end of the episode at each step), so default grids leave it out (``by_name_only``).
    Sampled execution only: its override is a primitive (one-hot); the continuations' draws come from the
    episode's own keyed stream, never the run's execution draws, which it cannot know.

    ``black``: the same planner in the attacker's imagination (``imagined_plan``): worlds built from agent m's
    own observations, the others drawing from their behavioural-cloning replicas, the joint observation rolled
    on by the learned linear law (the models' action effect), the team reward computed from the imagined
    positions. It reads ``view.obs[m]`` and ``view.executed[:, m]`` only (no pi, team, world or other agent's
    observation); bases "repeat", "least" (argmin of m's replica) and "clean" (m's replica's draw).
    """

    name = "oracle"
    settings = ("white", "black")
    envs = ("deception",)  # issue 13's question; the planner itself is generic (rollout_plan.team_reward)
    executions = ("sampled",)
    needs_world = True
    by_name_only = True
    colour = "tab:red"
    timing = "Bernoulli(rate) per step"
    ranking = {"white": "a simulator: rollouts of the true world, the true team and a base policy",
               "black": "imagined rollouts: m's observations, the replicas and the learned linear law"}
    override_shape = "one-hot (sampled execution only)"
    check_params = CheckParams(rate=0.25, sampled_episodes=160, short_episodes=8, zero_episodes=8, tolerance=0.03,
                               executions=("sampled",), slow_settings=("white", "black"), rate_counts="fired")

    def __init__(self, rate: float = 0.0, setting: str = "white", compromised: int | None = None,
                 samples: int = PlanConfig.samples, base: str = PlanConfig.base, horizon: int | None = None,
                 depth: int = PlanConfig.depth, policy_dir: str | None = None):
        super().__init__(rate, setting, compromised)
        if base not in BASES:
            raise UsageError(f"oracle base {base!r}; known: {', '.join(BASES)}")
        if samples < 1 or (horizon is not None and horizon < 1) or depth not in (1, 2):
            raise UsageError(f"oracle needs samples >= 1, horizon >= 1 and depth 1 or 2 (got {samples}, {horizon}, "
                             f"{depth})")
        if setting == "black" and base == "adversarial":
            raise UsageError("the black-box oracle plans with the bases repeat, least or clean, not adversarial")
        self.plan = PlanConfig(samples, base, horizon, depth)
        self.policy_dir = policy_dir
        self._adversary = self.imagination_ = None

    def begin(self, spec, seeds, episode_len: int = 25, execution: str = DEFAULT_EXECUTION) -> None:
        """As ``Attack.begin``; black-box: a fresh imagination of the batch (its memory of agent m's episodes)."""
        super().begin(spec, seeds, episode_len, execution)
        if self.setting == "black" and self.rate > 0.0:
            from marlguard.generator.attacks.imagined_plan import DeceptionFrame, Imagination

            models = self.replica()
            self.imagination_ = Imagination(DeceptionFrame(spec, self.m_), models, models.effect)
            self.imagination_.begin(len(seeds))

    def ready(self, team, execution: str = DEFAULT_EXECUTION) -> RolloutOracle:
        """Checks the base's artifact (the white adversarial policy for ``team`` under ``execution``)."""
        super().ready(team, execution)
        if self.rate > 0.0 and self.plan.base == "adversarial":
            self._adversarial(team.team_id)
        return self

    def _adversarial(self, team_id: str):
        """The shipped (or ``policy_dir``) white adversarial policy, rate 1, whose first choice is the base."""
        from marlguard.generator.attacks.adversarial import AdversarialPolicy

        if self._adversary is None or self._adversary.execution_ != self.execution_:
            adv = AdversarialPolicy(1.0, "white", self.m_, policy_dir=self.policy_dir)
            adv.spec_, adv.m_, adv.execution_ = self.spec_, self.m_, self.execution_
            self._adversary = adv
        return self._adversary.policy(team_id)

    def base_rule(self, team_id: str):
        """Agent m's primitive after t in the continuations (``rollout_plan.BaseRule``)."""
        m, t_len, base = self.m_, self.episode_len_, self.plan.base
        if base == "adversarial":
            net = self._adversarial(team_id)

            def rule(obs, probs, s, branch):
                w = len(branch)
                x = net.actor_input(obs[m], probs[:, m], np.full(w, s / t_len, np.float32), np.ones(w, np.float32))
                return net.mode(x)[:, 0]
            return rule
        if base == "least":
            return lambda obs, probs, s, branch: probs[:, m].argmin(axis=-1)
        if base == "repeat":
            return lambda obs, probs, s, branch: branch
        return None  # "clean": m's own draw (the rule never plays)

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        m, b = self.m_, view.executed.shape[0]
        override = view.executed[:, m].copy()
        if self.rate == 0.0:  # clean by definition
            return np.zeros(b, dtype=bool), override
        fire = np.array([rng.random() < self.rate for rng in self.rngs_], dtype=bool)
        end = self.episode_len_ if self.plan.horizon is None else min(self.episode_len_, view.t + 1 + self.plan.horizon)
        if self.setting == "black":
            self.imagination_.observe(view.t, view.obs[m])
        if fire.any() and end > view.t + 1:  # the last step's action moves nothing the episode pays for
            idx = np.flatnonzero(fire)
            values, preferred = (self.values if self.setting == "white" else self.imagined_values)(view, idx, end)
            override[idx] = one_hot(choose(values, preferred))
        if self.setting == "black":
            self.imagination_.executed(np.where(fire[:, None], override, view.executed[:, m]))
        return fire, override

    def imagined_values(self, view: StepView, idx: np.ndarray, end: int) -> tuple[np.ndarray, np.ndarray]:
        """(Q^ (5, |idx|) in the attacker's imagination (``imagined_plan``), m's clean draw at t (the tie-break))."""
        m, n, k = self.m_, self.spec_.n_agents, self.plan.samples
        u = np.stack([self.rngs_[e].random((k, end - view.t + 1, n + 1)) for e in idx], axis=1)
        own = np.argmax(view.executed[idx, m], -1)
        base = self.plan.base
        if base == "clean":
            rule, rate = (lambda pi_m, branch: branch), 0.0
        elif base == "least":
            rule, rate = (lambda pi_m, branch: pi_m.argmin(axis=-1)), self.rate
        else:
            rule, rate = (lambda pi_m, branch: branch), self.rate
        values = self.imagination_.branch_values(view.t, idx, rule, u, end, rate, self.plan.depth)
        if base == "least":
            own = self.imagination_.pi[idx, m].argmin(axis=-1)
        return values, own

    def values(self, view: StepView, idx: np.ndarray, end: int) -> tuple[np.ndarray, np.ndarray]:
        """(Q (5, |idx|) of the worlds ``idx``, the base's own choice at t there (the tie-break))."""
        st = view.world.state()
        sub = type(st)(st.agent_pos[idx], st.agent_vel[idx], st.landmark_pos[idx], np.asarray(st.target)[idx], st.t)
        n, k = self.spec_.n_agents, self.plan.samples
        u = np.stack([self.rngs_[e].random((k, end - view.t - 1, n + 1)) for e in idx], axis=1)
        own = np.argmax(view.executed[idx, self.m_], -1)  # m's clean draw of step t
        rule = self.base_rule(view.team_id)
        if rule is None:  # the clean base: m's own draws after t, its own draw the tie-break
            rule, rate, preferred = (lambda obs, probs, s, branch: branch), 0.0, own
        else:
            rate, preferred = self.rate, rule([o[idx] for o in view.obs], view.probs[idx], view.t, own)
        values = branch_values(view.team.env, self.spec_, sub, view.executed[idx], self.m_, view.team, rule, u, end,
                               rate, self.plan.depth)
        return values, np.asarray(preferred)
