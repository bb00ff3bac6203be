"""The distribution-matching attack: every override is a draw from the policy, correlated over time."""

from __future__ import annotations

import numpy as np

from marlguard.generator.attacks.base import Attack, StepView
from marlguard.generator.attacks.check_params import CheckParams
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.envspec import ACTION_DIM
from marlguard.streams.errors import UsageError

ORDERS = ("policy", "lookahead")
SCHEDULES = ("steps", "window")
LOOKAHEAD_HORIZON = 2  # an action at t moves agent m from t + 2 on (see world_kl): the first reward it changes


class Matched(Attack):
    """Overrides agent m with a draw from its own policy, taken at a uniform the attacker holds fixed:

        sigma_t  = the five primitives ordered most harmful first (``order``)
        K_t      = sigma_t(j*),  j* = #{ j : pi(sigma_t(0)|o_t) + ... + pi(sigma_t(j)|o_t) <= u_t }
        override = e_K_t  (one-hot, as every action under sampled execution)
        u_t      = U_s for every step t of segment s (``segment`` steps; 0: the whole episode), U_s ~ U(0, 1)
        fire_t   = the attacker controls step t (``schedule``), so that E[#controlled / T] = rate

    For any order that depends on the state and a uniform independent of the state,
    P(K_t = k | o_t) = pi(k | o_t): a step's override is distributed as the policy's own draw, and its
    conditional p-value as a clean step's. Holding u fixed makes consecutive overrides agree in harm rank
    (a low U_s picks the most harmful plausible primitive at every step): the damage comes from that
    correlation, not from any single implausible action. The identity is exact where u is independent of
    the state, at a segment's first step; later in a segment m's own moves carry information about U_s into
    o_t, and the executed primitives' rank frequencies drift from pi's by a few points (tests/test_matched.py
    bounds it). That drift is the price of any damage: a law equal to pi(.|o_t) given the whole history is
    the clean process itself (``segment=1``, a fresh uniform every step, does no damage), and o_t carries
    much of that history (m's own position and velocity).

    ``order``: "policy", least preferred first (sigma_t = argsort pi_m, the random attack's ranking);
    "lookahead" (white-box), the team's mean reward ``LOOKAHEAD_HORIZON`` steps after each primitive,
    simulated on copies of the world with the team's own policy after it, lowest first (black-box falls
    back to "policy" on its replica). ``schedule``: "steps", each step controlled independently with
    probability rate; "window", one block of rate x T consecutive steps (its length floor(rate T) +
    Bernoulli(frac(rate T))) at a uniform start. Rate counts the steps the attacker controls; truth marks
    only those whose override differs from the clean draw (two draws of pi agree with chance sum_k pi_k^2),
    so the realised rate is lower. White-box reads the true pi_m; black-box draws from its replica's, so its
    overrides match the replica, not the policy. Defaults (policy order, U held over the episode, one window)
    were chosen on attack_calibration seeds (generator/RESULTS.md). Sampled execution only: under soft execution the executed
    vector is pi itself, so any override that changes it is visible in one step (refused in one line).
    """

    name = "matched"
    settings = ("white", "black")
    executions = ("sampled",)
    needs_world = True  # white-box "lookahead" simulates every primitive on copies of the world
    colour = "tab:cyan"
    timing = "one window of rate x T consecutive steps at a uniform start (the default schedule)"
    ranking = {"white": "a draw from the true pi at a uniform held over the episode",
               "black": "a draw from the replica's pi at a uniform held over the episode"}
    override_shape = "one-hot (sampled execution only)"
    check_params = CheckParams(executions=("sampled",), rate_counts="fired")

    def __init__(self, rate: float = 0.0, setting: str = "white", compromised: int | None = None,
                 order: str = "policy", segment: int = 0, schedule: str = "window"):
        super().__init__(rate, setting, compromised)
        if order not in ORDERS:
            raise UsageError(f"matched order {order!r}; known: {', '.join(ORDERS)}")
        if schedule not in SCHEDULES:
            raise UsageError(f"matched schedule {schedule!r}; known: {', '.join(SCHEDULES)}")
        if segment < 0:
            raise UsageError(f"matched segment {segment} < 0 (0: the whole episode)")
        self.order, self.segment, self.schedule = order, int(segment), schedule

    def begin(self, spec, seeds, episode_len: int = 25, execution: str = DEFAULT_EXECUTION) -> None:
        """Draws every episode's segment uniforms and controlled steps up front, from its own stream."""
        super().begin(spec, seeds, episode_len, execution)
        seg = self.segment or episode_len
        n_seg = -(-episode_len // seg)
        self.u_ = np.array([rng.random(n_seg) for rng in self.rngs_]).reshape(len(seeds), n_seg)
        self.control_ = np.array([self._controlled(rng, episode_len) for rng in self.rngs_],
                                 dtype=bool).reshape(len(seeds), episode_len)

    def _controlled(self, rng: np.random.Generator, t_len: int) -> np.ndarray:
        """(T,) bool: the steps of one episode the attacker controls, E[share] = rate."""
        if self.schedule == "steps":
            return rng.random(t_len) < self.rate
        whole = self.rate * t_len
        n = int(np.floor(whole)) + int(rng.random() < whole - np.floor(whole))
        start = int(rng.integers(0, t_len - n + 1))
        return (np.arange(t_len) >= start) & (np.arange(t_len) < start + n)

    def harm_order(self, view: StepView, p: np.ndarray) -> np.ndarray:
        """(B, 5) primitives most harmful first."""
        if self.order == "lookahead" and self.setting == "white":
            return np.argsort(lookahead_reward(view.world, view.team, view.executed, self.m_), axis=-1, kind="stable")
        return np.argsort(p, axis=-1, kind="stable")

    def decide(self, view: StepView) -> tuple[np.ndarray, np.ndarray]:
        m, b = self.m_, view.executed.shape[0]
        fire = self.control_[:, view.t]
        p = np.asarray(self.pi(view), dtype=np.float64)  # every step: a black-box replica's window stays complete
        if not fire.any():  # nothing to override (rate 0, uncontrolled steps): no ordering work
            return fire, view.executed[:, m].copy()
        u = self.u_[:, view.t // (self.segment or self.episode_len_)]
        k = inverse_cdf(p, self.harm_order(view, p), u)
        override = np.zeros((b, ACTION_DIM), np.float32)
        override[np.arange(b), k] = 1.0
        return fire, override


def inverse_cdf(probs: np.ndarray, order: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(B,) the primitive K whose interval holds u when pi's mass is laid out along [0, 1) in ``order``:
    P(K = k) = pi_k for u ~ U(0, 1), whatever the order. u is scaled by the total, so K is always valid."""
    laid = np.take_along_axis(probs, order, axis=-1).cumsum(-1)
    j = np.minimum((laid <= (u * laid[:, -1])[:, None]).sum(-1), probs.shape[-1] - 1)
    return order[np.arange(len(u)), j]


def lookahead_reward(world, team, executed: np.ndarray, m: int, horizon: int = LOOKAHEAD_HORIZON) -> np.ndarray:
    """(B, 5) the good agents' mean reward ``horizon`` steps after agent m executes each primitive now (the
    team acting as sampled at this step, then by its own policy's vector), simulated on copies of the world."""
    from marlguard.generator.envs.twin import Twin

    b, st = executed.shape[0], world.state()
    tile = lambda x: np.tile(x, (ACTION_DIM,) + (1,) * (np.ndim(x) - 1))  # noqa: E731 - (B, ...) -> (5 B, ...)
    twin = Twin(team.env, n_worlds=ACTION_DIM * b, episode_len=st.t + horizon, continuous=True)
    twin.set_state(tile(st.agent_pos), tile(st.landmark_pos), tile(st.agent_vel),
                   target=tile(np.asarray(st.target)) if twin.spec.has_target else None, t=st.t)
    joint = tile(executed).copy()
    joint[:, m] = np.repeat(np.eye(ACTION_DIM, dtype=np.float32), b, axis=0)
    obs, rewards = twin.step(joint)
    for _ in range(horizon - 1):
        obs, rewards = twin.step(team.act(obs))
    good = list(team.spec.good_agents)
    return rewards[:, good].mean(-1).reshape(ACTION_DIM, b).T
