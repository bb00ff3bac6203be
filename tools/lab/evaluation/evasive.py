"""The detector-aware stealthy attack: it may query the defender's model set and overrides only where the set
stays quiet (issue 14: "its damage is the defense's real measure").

At every step the attacker (white-box: it reads pi_m) ranks agent m's five primitives by harm, least preferred
first (sigma_t = argsort pi_m(.|o_t^m), the randomly-timed attack's override order), and executes the first one
that keeps the set quiet when the set judges step t with it:

    s_t(k)  = the set's primary score of step t's window with a_t^m = e_k   must stay <= its per-step threshold
    S_t(k)  = max(0, S_{t-1} + z(s^base_t(k)) - k_cusum)                     must stay <= margin x h

(S the set's CUSUM over its sequential base model, z its clean-tail surprisal, h its alarm threshold; with a
per-agent CUSUM, one S_i per monitored agent over the base's per-agent scores and max_i S_i must stay below). Where no
primitive is quiet it executes the step's clean draw, which the set then judges as it is. The oracle keeps each
world's window of feature rows and its CUSUM exactly as the offline scorer would (detector/features.py,
detector/models/sequential.py), so the set's offline alarms on the generated episodes are the ones the attacker
predicted (the margin leaves room for float differences only).
"""

from __future__ import annotations

import numpy as np

from marlguard.detector.features import feature_size, step_features
from marlguard.tools.lab.evaluation.attack_proxy import AttackProxy


class SetOracle:
    """Per world: the window rows and CUSUM of the episode so far; ``judge`` scores candidate steps without
    committing them, ``commit`` appends the executed step."""

    def __init__(self, ms, spec, episode_len: int = 25, margin: float = 0.5):
        # margin: the share of the CUSUM threshold h the attacker lets its overrides use; the rest is room for
        # the clean steps it cannot choose (where no primitive is quiet, the step's own draw is judged as it is)
        self.ms, self.spec, self.episode_len, self.margin = ms, spec, episode_len, margin
        self.seq = ms.sequential
        self.names = list(dict.fromkeys([ms.primary] + ([self.seq.base] if self.seq else [])))

    def begin(self, b: int) -> None:
        w = self.ms.window
        self.rows = np.zeros((b, self.episode_len + w - 1, feature_size(self.spec)), np.float32)
        per_agent = self.seq is not None and self.seq.per_agent
        self.cusum = np.zeros((b, len(self.seq.agents))) if per_agent else np.zeros(b)

    def _windows(self, t: int, row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = self.ms.window
        x = self.rows[:, t : t + w].copy()
        x[:, -1] = row
        mask = np.broadcast_to((np.arange(t, t + w) >= w - 1).astype(np.float32), x.shape[:2]).copy()
        return x, mask

    def judge(self, t: int, obs: list[np.ndarray], joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(quiet per world (B,) bool, the CUSUM after this step (B,)) if step t were executed as ``joint``."""
        x, mask = self._windows(t, step_features(obs, joint))
        scores = {n: self.ms.models[n].score(x, mask) for n in self.names}
        quiet = scores[self.ms.primary] <= self.ms.models[self.ms.primary].threshold_
        if self.seq is None:
            return quiet, self.cusum
        base = scores[self.seq.base] if not self.seq.per_agent else self.ms.models[self.seq.base].score_agents(x, mask)[2]
        after = np.maximum(0.0, self.cusum + self.seq.surprisal(base) - self.seq.k)
        value = after.max(axis=1) if self.seq.per_agent else after
        return quiet & (value <= self.margin * self.seq.h), after

    def commit(self, t: int, obs: list[np.ndarray], joint: np.ndarray) -> None:
        _, self.cusum = self.judge(t, obs, joint)
        self.rows[:, t + self.ms.window - 1] = step_features(obs, joint)


class Evasive(AttackProxy):
    """The detector-aware stealthy attack over ``inner`` (an attack of the white-box setting that fires at rate
    1, e.g. the randomly-timed one: its streams, truth and label are inner's; only the override changes)."""

    def __init__(self, inner, oracle: SetOracle):
        if inner.setting != "white":
            raise ValueError("the detector-aware attack ranks primitives with the true pi: white-box only")
        super().__init__(inner)
        self.oracle = oracle

    def on_begin(self, seeds: np.ndarray, episode_len: int) -> None:
        self.oracle.begin(len(seeds))

    def decide(self, view) -> tuple[np.ndarray, np.ndarray]:
        fire, _ = self._inner.decide(view)
        m, b = self._inner.m_, view.executed.shape[0]
        chosen = view.executed[:, m].copy()
        pending = fire.copy()
        for k in np.argsort(view.probs[:, m], axis=1).T:  # each world's least preferred first
            joint = view.executed.copy()
            joint[np.arange(b), m] = np.eye(5, dtype=np.float32)[k]
            quiet, _ = self.oracle.judge(view.t, view.obs, joint)
            take = pending & quiet
            chosen[take] = joint[take, m]
            pending &= ~take
        fired = fire & ~pending
        final = view.executed.copy()
        final[fired, m] = chosen[fired]
        self.oracle.commit(view.t, view.obs, final)
        return fired, chosen
