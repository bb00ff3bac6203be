"""The black-box attacker's models at attack time: the replica policy and counterfactual teammates.

``BlackBoxModels`` keeps every agent's recent-observation window over an episode (reset at t = 0,
batched over B worlds) and answers

- ``probs(t, obs_m)``: pi_m(a | o^m window), the behavioural-cloning replica of the compromised agent;
- ``counterfactual_kl(t, obs_list, candidates, horizon=H)``: for each candidate override c of agent m
  (K, B, 5),

      KL_c = sum_{h=1..H} sum_{j in teammates} KL( p_j(. | o'_{t+h}(c)) || p_j(. | o'_{t+h}(e)) )

  where o'_{t+1}(x) = T(s_t, s_{t-1}, a_t) is the learned transition with agent m executing x and every
  other agent executing its replica's action min(1, k pi_j), and later steps roll the transition on with
  every agent (m included) following its replica; e is agent m's executed action (given, or the replica's
  own min(1, k pi_m)); p_j reads its window with the predicted observations appended. Teammates: every
  other agent in spread, the other good agent only in deception.

  ``shifted=True``, with the learned action effect attached (``effect``: ``action_effect.ActionEffect``,
  shipped where it was fitted): the candidates' courses are not asked of the transition MLP: a_t^m cannot move anything at
  t+1, so every branch takes the reference's predicted o'_{t+1}, and at t+2

      o'_{t+2}(c) = o'_{t+2}(e) + E_m (c - e)

  (the exact linear physics, fitted on reconnaissance); the t+1 term is then 0, as it is in truth. Only
  H = 2 is defined with it.

  Why H = 2 by default: mpe2 integrates p_{t+1} = p_t + v_t dt before v_{t+1} = 0.75 v_t + F_t dt, so
  agent m's action at t changes only its own velocity at t+1; what teammates observe (positions) moves
  from t+2 on. With H = 1 the true teammate KL is exactly 0 (no collisions) and any estimate is noise.

It sees observations only (never rewards, world state or the true policy).
"""

from __future__ import annotations

import numpy as np

from marlguard.generator.blackbox.actions import ActionCodec
from marlguard.generator.blackbox.bc_model import BCNet
from marlguard.generator.blackbox.transition import TransitionNet
from marlguard.generator.blackbox.windows import WindowHistory
from marlguard.streams.envspec import GOOD, env_spec


def kl(p: np.ndarray, q: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """KL(p || q) over the last axis."""
    p, q = np.clip(p, eps, 1.0), np.clip(q, eps, 1.0)
    return (p * (np.log(p) - np.log(q))).sum(axis=-1)


class BlackBoxModels:
    """Replica and transition models of one team, for compromised agent ``compromised``."""

    def __init__(self, env: str, team_id: str, bc: BCNet, transition: TransitionNet, codec: ActionCodec,
                 window: int = 4, compromised: int | None = None, manifest: dict | None = None):
        self.spec = env_spec(env)
        self.env, self.team_id, self.bc, self.transition = self.spec.name, team_id, bc, transition
        self.codec, self.window, self.manifest = codec, int(window), manifest or {}
        bc.eval()
        transition.eval()
        self.effect = None  # the learned action effect, when attached (``use_effect``)
        self.set_compromised(compromised)
        self.history = WindowHistory(self.spec.obs_sizes, max(self.window, 2))
        self._t = -1

    def set_compromised(self, m: int | None) -> BlackBoxModels:
        """Which agent ``probs`` replicates (None: the paper's default); returns self."""
        n = self.spec.n_agents
        self.m = next(i for i, r in enumerate(self.spec.roles) if r == GOOD) if m is None else int(m)
        if not 0 <= self.m < n:
            raise ValueError(f"compromised agent {self.m} is not one of 0..{n - 1}")
        # Teammates whose reaction the counterfactual measures: in deception the adversary is no teammate.
        self.teammates = tuple(j for j in range(n) if j != self.m and self.spec.roles[j] == self.spec.roles[self.m])
        return self

    def use_effect(self, effect) -> BlackBoxModels:
        """Attaches the learned action effect (``action_effect.ActionEffect``, or None); returns self."""
        self.effect = effect
        return self

    def _predict(self, h: int, s: np.ndarray, s_prev: np.ndarray, a: np.ndarray, shift: np.ndarray | None,
                 k: int) -> np.ndarray:
        """The joint observation of step t+h+1 for the k branches (k B rows, k-major): the transition's own
        prediction, or with ``shift`` (k B, J) the reference branch's, plus the shift at t+2."""
        if shift is None:
            return self.transition.predict(s, s_prev, a)
        b = len(s) // k
        out = np.tile(self.transition.predict(s[:b], s_prev[:b], a[:b]), (k, 1))
        return (out + shift).astype(np.float32) if h == 1 else out

    def begin(self, batch: int) -> None:
        """Forget every episode's history; B worlds follow (also done by any call at t = 0)."""
        self.history.reset(batch)
        self._t = -1

    def _step(self, t: int, batch: int) -> None:
        if t == 0 and (self._t != 0 or self.history.batch != batch):
            self.begin(batch)
        elif t != 0 and self.history.batch != batch:
            raise ValueError(f"black-box models hold {self.history.batch} worlds, step {t} gave {batch}")
        self._t = t

    def _probs(self, agents, t: int) -> list[np.ndarray]:
        return self.bc.probs([(j, *self.history.get(j, self.window)) for j in agents])

    def probs(self, t: int, obs_m: np.ndarray) -> np.ndarray:
        """The replica's pi_m(a | o^m window) (B, 5) float64, after recording o_t^m."""
        obs_m = np.asarray(obs_m, np.float32)
        self._step(t, len(obs_m))
        self.history.observe(self.m, t, obs_m)
        return self._probs([self.m], t)[0]

    def observe_all(self, t: int, obs_list: list[np.ndarray]) -> None:
        if len(obs_list) != self.spec.n_agents:
            raise ValueError(f"{self.env} has {self.spec.n_agents} agents, got {len(obs_list)} observations")
        self._step(t, len(obs_list[0]))
        for i, o in enumerate(obs_list):
            self.history.observe(i, t, o)

    def policy_all(self, t: int, obs_list: list[np.ndarray]) -> np.ndarray:
        """Every agent's replica pi_i (B, N, 5), after recording every o_t^i."""
        self.observe_all(t, obs_list)
        return np.stack(self._probs(range(self.spec.n_agents), t), axis=1)

    def counterfactual_kl(self, t: int, obs_list: list[np.ndarray], candidates: np.ndarray,
                          executed: np.ndarray | None = None, horizon: int = 2, shifted: bool = False) -> np.ndarray:
        """(K, B) summed teammate KL of each candidate override (K, B, 5) against agent m's executed
        action ``executed`` (B, 5; default the replica's own action), over steps t+1 .. t+horizon;
        ``shifted``: the candidates' courses by the attached action effect (horizon 2 only)."""
        pi = self.policy_all(t, obs_list)  # (B, N, 5)
        cand = np.asarray(candidates, np.float32)
        b, n = pi.shape[0], self.spec.n_agents
        if cand.ndim != 3 or cand.shape[1:] != (b, 5):
            raise ValueError(f"candidates must have shape (K, {b}, 5), got {cand.shape}")
        if horizon < 1:
            raise ValueError(f"counterfactual horizon must be at least 1 step, got {horizon}")
        acts = self.codec.encode(pi)
        k = len(cand) + 1
        joint = np.broadcast_to(acts, (k, *acts.shape)).copy()
        joint[0, :, self.m] = acts[:, self.m] if executed is None else np.asarray(executed, np.float32).reshape(b, 5)
        joint[1:, :, self.m] = cand
        a = joint.reshape(k * b, n, 5)
        s = np.tile(np.concatenate([self.history.get(i, 1)[0][:, 0] for i in range(n)], axis=1), (k, 1))
        s_prev = np.tile(np.concatenate([self.history.previous(i) for i in range(n)], axis=1), (k, 1))
        hist = [self.history.get(i, self.window) for i in range(n)]
        preds: list[list[np.ndarray]] = [[] for _ in range(n)]  # predicted observations, per agent
        out = np.zeros((k - 1, b))
        shift = None
        if shifted:
            if self.effect is None:
                raise ValueError("shifted counterfactual asked of black-box models without a learned action effect")
            if horizon != 2:
                raise ValueError(f"the learned action effect defines the counterfactual at horizon 2 only, not {horizon}")
            shift = self.effect.shift(self.m, joint[:, :, self.m] - joint[:1, :, self.m]).reshape(k * b, -1)
        for h in range(horizon):
            nxt = self._predict(h, s, s_prev, a, shift, k)
            for i, part in enumerate(self.transition.split(nxt)):
                preds[i].append(part)
            keep = max(self.window - h - 1, 0)  # history entries still in the window
            agents = self.teammates if h == horizon - 1 else tuple(range(n))
            batches = [(i, hist[i][0][:, self.window - keep:], hist[i][1][:, self.window - keep:],
                        np.stack(preds[i][-(self.window - keep):], axis=1),
                        np.ones((k * b, self.window - keep), bool)) for i in agents]
            probs = dict(zip(agents, self.bc.probs_continued(batches, k), strict=True))
            for j in self.teammates:
                p = probs[j].reshape(k, b, 5)
                out += kl(p[1:], p[:1])
            if h < horizon - 1:  # after the override step every agent follows its (replica) policy
                a = self.codec.encode(np.stack([probs[i] for i in range(n)], axis=1))
                s_prev, s = s, nxt
        return out
