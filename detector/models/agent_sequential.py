"""A per-agent sequential detector: one CUSUM per monitored agent over the base model's per-agent scores.

The base model declares ``per_agent_scores`` (likelihood, policy_check): its ``agent_scores`` are c_i,t per
monitored agent i, already on the clean-tail surprisal scale (likelihood: c_i,t = -log of agent i's
empirical clean tail probability, so c ~ Exp(1) on clean steps up to the resolution of its table). Per
episode and agent,

    z_i,t = min(c_i,t, z_cap),   S_i,-1 = 0,   S_i,t = max(0, S_i,t-1 + z_i,t - k),

and the episode alarms at the first t with max_i S_i,t > h, blaming the agent whose statistic crossed
(argmax_i S_i,t; nobody on a tie, as detector/models/blame.py). One alarm per episode.

``k`` (the drift allowance) is the ``drift_quantile`` of clean validation z (pooled over agents), chosen by
:meth:`AgentCusum.choose_drift` on held-out attacked *validation* episodes (never test data): the
quantile detecting most of them at or after their first override, ties to the earlier median alarm. A step
with z > k + h alarms on its own, so the delay can be 0 when the first override is very surprising; with k
near a high clean quantile, ordinary clean steps (z <= k) add nothing and S returns to 0.

``h`` bounds the union of the per-agent statistics: the (1 - alpha) quantile ("higher") over >= MIN_EPISODES
clean validation episodes of max_{t, i} S_i,t, so at most ``alpha`` of them ever alarm.

``z_cap`` (None: no cap) bounds one step's contribution. The likelihood's c is already bounded by
log(K + 1) + eps s (its calibration table of K points and its tie-break), so no cap is needed there, and a
cap at or below k + h would make a one-step alarm impossible.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from marlguard.detector.models.blame import blame
from marlguard.detector.models.sequential import DRIFT_GRID_AGENT, choose_drift, crossings

logger = logging.getLogger(__name__)

MIN_EPISODES = 2000
"""Clean validation episodes h should come from (fewer: fitted anyway, with a warning)."""


@dataclass
class AgentCusum:
    """Per monitored agent a CUSUM with drift ``k``, alarm when the largest exceeds ``h``; ``agents`` are
    the environment indices of the base model's ``agent_scores`` columns (its monitored agents)."""

    base: str
    agents: list = field(default_factory=list)
    k: float = 0.0
    h: float = 0.0
    drift_quantile: float = 0.99
    alpha: float = 0.01
    z_cap: float | None = None
    clean_episodes: int = 0  # clean validation episodes h was calibrated on

    kind: ClassVar[str] = "agent_cusum"
    statistic: ClassVar[str] = "agent_cusum"  # the statistic's name in alarm records (streams.records.Alarm)
    per_agent: ClassVar[bool] = True  # runs over the base model's (R, agents) per-agent scores

    # -- the statistic, one step at a time (live and offline share these) ------------------------------
    def surprisal(self, c: np.ndarray) -> np.ndarray:
        """z of the module docstring, (R, agents) float64."""
        z = np.asarray(c, np.float64)
        return z if self.z_cap is None else np.minimum(z, self.z_cap)

    def start(self) -> tuple:
        return (0.0,) * len(self.agents)

    def advance(self, state: tuple, z) -> tuple:
        """S_t from S_{t-1} = ``state`` and the step's z (one per agent)."""
        k = self.k
        return tuple(max(0.0, s + float(zi) - k) for s, zi in zip(state, z, strict=True))

    @staticmethod
    def value(state: tuple) -> float:
        return max(state)

    def crossing_agent(self, state: tuple) -> int:
        """The agent whose statistic crossed (the largest; NO_AGENT on a tie)."""
        return int(blame(np.asarray([state]), self.agents)[0])

    # -- calibration -----------------------------------------------------------------------------------
    def fit(self, c: np.ndarray, episode: np.ndarray, t: np.ndarray) -> AgentCusum:
        """k and h from clean validation rows: ``c`` (R, agents) per-agent scores."""
        z = self.surprisal(c)
        self.k = float(np.quantile(z, self.drift_quantile))
        self.h = 0.0
        peaks = episode_peaks(self, z, episode, t)
        self.clean_episodes = len(peaks)
        if len(peaks) < MIN_EPISODES:
            logger.warning("per-agent CUSUM calibrated on %d clean episodes (fewer than %d)", len(peaks),
                           MIN_EPISODES)
        self.h = float(np.quantile(peaks, 1.0 - self.alpha, method="higher"))
        return self

    def choose_drift(self, clean: tuple, attacked: tuple, grid=DRIFT_GRID_AGENT) -> AgentCusum:
        """Refits with each drift quantile of ``grid`` on ``clean`` = (c, episode, t) validation rows and keeps
        the one detecting most ``attacked`` = (c, episode, t, y) episodes at or after their first override
        (ties: the earlier median alarm)."""
        return choose_drift(self, clean, attacked, grid)

    def alarms(self, c: np.ndarray, episode: np.ndarray, t: np.ndarray) -> dict[int, int]:
        """Episode -> the step of its one alarm."""
        return {int(episode[row]): int(t[row]) for row, _, _ in crossings(self, self.surprisal(c), episode, t)}

    def state(self) -> dict:
        return {"kind": self.kind, "base": self.base, "agents": [int(a) for a in self.agents], "k": self.k,
                "h": self.h, "drift_quantile": self.drift_quantile, "alpha": self.alpha, "z_cap": self.z_cap,
                "clean_episodes": self.clean_episodes}


def episode_peaks(seq, z: np.ndarray, episode: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per episode max_t of the statistic's value (h = inf: no episode stops at an alarm)."""
    peaks: dict[int, float] = {}
    order = np.lexsort((t, episode))
    state, last = None, None
    for row in order.tolist():
        e = int(episode[row])
        if e != last:
            state, last = seq.start(), e
        state = seq.advance(state, z[row])
        peaks[e] = max(peaks.get(e, 0.0), seq.value(state))
    return np.asarray(list(peaks.values()))


def sequential_from_state(state: dict):
    """The sequential detector a manifest's "sequential" entry describes (no "kind": the per-window CUSUM of
    sets saved before the per-agent one)."""
    from marlguard.detector.models.sequential import Cusum
    from marlguard.streams.errors import ArtifactError

    state = dict(state)
    kind = state.pop("kind", Cusum.kind)
    kinds = {Cusum.kind: Cusum, AgentCusum.kind: AgentCusum}
    if kind not in kinds:
        raise ArtifactError(f"unknown sequential detector {kind!r} (known: {', '.join(kinds)})")
    return kinds[kind](**state)


def sequential_input(seq, scores) -> np.ndarray:
    """z of every row: the detector's surprisal of its base model's scores, or of the per-agent scores
    (``scores.agents``, model_set.Scores) for a per-agent detector."""
    if seq.per_agent:
        if getattr(scores, "agents", None) is None:
            raise ValueError(f"the {seq.statistic} detector needs {seq.base}'s per-agent scores")
        return seq.surprisal(scores.agents)
    return seq.surprisal(scores[seq.base])
