"""A per-agent sequential detector: one CUSUM per monitored agent over the base model's per-agent scores.

The base model declares ``per_agent_scores`` (likelihood, policy_check): its ``agent_scores`` are c_i,t per
monitored agent i, already on the clean-tail surprisal scale (likelihood: c_i,t = -log of agent i's
empirical clean tail probability, so p_i,t = e^(-c_i,t) ~ U(0, 1) and c ~ Exp(1) on clean steps up to the
resolution of its table). Each step adds an increment z_i,t, one of two kinds:

    drift (rho None):     z_i,t = min(c_i,t, z_cap) - k
    mixture LR (rho set): z_i,t = log(1 - rho + rho * lam * e^((1 - lam) c_i,t)),   k = 0

The mixture LR is the log likelihood ratio of one step's p-value under "overridden with probability rho,
an overridden step's p ~ Beta(lam, 1)" (density lam p^(lam - 1), small lam: small p) against clean
(p ~ U(0, 1)): unlike c - k it lets a run of moderately surprising steps accumulate while a clean step
costs at most log(1 - rho + rho lam) < 0. Then, per episode and agent,

    S_i,-1 = 0,   S_i,t = max(0, S_i,t-1 + z_i,t),

and the episode alarms at the first t with max_i S_i,t > h, blaming the agent whose statistic crossed
(argmax_i S_i,t; nobody on a tie, as detector/models/blame.py). One alarm per episode.

The increment (a drift quantile, or a (rho, lam) pair) is chosen by :meth:`AgentCusum.choose_increment` on
held-out attacked *validation* episodes (never test data): the candidate of ``DRIFT_GRID_AGENT`` and
``MIXTURE_GRID`` detecting most of them at or after their first override with a median delay of at most
``MAX_DELAY`` steps in each group of them (each attacked dataset), ties to the earlier median alarm. ``k`` (drift) is the ``drift_quantile`` of clean
validation c (pooled over agents).

``h`` bounds the union of the per-agent statistics on clean episodes (detector/models/episode_budget.py):
the smallest h such that the one-sided ``confidence`` Clopper-Pearson upper bound of the share of >=
MIN_EPISODES clean validation episodes with max_{t, i} S_i,t > h is at most ``alpha`` (confidence 0: at
most floor(alpha n) of them alarm, the rule of the sets calibrated before it).

``z_cap`` (None: no cap) bounds c before the drift. The likelihood's c is already bounded by log(K + 1) +
eps s (its calibration table of K points and its tie-break), so no cap is needed there, and a cap at or
below k + h would make a one-step alarm impossible.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from marlguard.detector.models.blame import blame
from marlguard.detector.models.episode_budget import budget_threshold
from marlguard.detector.models.sequential import DRIFT_GRID_AGENT, choose, choose_drift

logger = logging.getLogger(__name__)

MIN_EPISODES = 2000
"""Clean validation episodes h should come from (fewer: fitted anyway, with a warning)."""
MIXTURE_GRID = tuple((rho, lam) for rho in (0.05, 0.1, 0.25, 0.5) for lam in (0.02, 0.05, 0.1, 0.2, 0.4))
"""The (rho, lam) pairs of the mixture-LR increment :meth:`AgentCusum.choose_increment` tries."""
MAX_DELAY = 1.0
"""The largest median delay (steps after the first override) a chosen increment may have (issue 14)."""


@dataclass
class AgentCusum:
    """Per monitored agent a CUSUM with drift ``k``, alarm when the largest exceeds ``h``; ``agents`` are
    the environment indices of the base model's ``agent_scores`` columns (its monitored agents)."""

    base: str
    agents: list = field(default_factory=list)
    k: float = 0.0
    h: float = 0.0
    drift_quantile: float | None = 0.99  # the drift increment's (None with the mixture LR)
    alpha: float = 0.01
    z_cap: float | None = None
    clean_episodes: int = 0  # clean validation episodes h was calibrated on
    rho: float | None = None  # mixture LR: the override share of the alternative (None: the drift increment)
    lam: float | None = None  # mixture LR: the alternative's Beta(lam, 1) p-value shape
    confidence: float = 0.0  # of the Clopper-Pearson bound on the clean alarm rate (0: the sample rate)

    kind: ClassVar[str] = "agent_cusum"
    statistic: ClassVar[str] = "agent_cusum"  # the statistic's name in alarm records (streams.records.Alarm)
    per_agent: ClassVar[bool] = True  # runs over the base model's (R, agents) per-agent scores

    # -- the statistic, one step at a time (live and offline share these) ------------------------------
    def surprisal(self, c: np.ndarray) -> np.ndarray:
        """z_i,t + k of the module docstring (k is subtracted in :meth:`advance`), (R, agents) float64."""
        z = np.asarray(c, np.float64)
        if self.z_cap is not None:
            z = np.minimum(z, self.z_cap)
        if self.rho is None:
            return z
        # log(1 - rho + rho lam e^{(1-lam) z}) as a log-sum-exp: finite for every finite z (the plain form
        # overflows to inf past z ~ 790, and an infinite statistic is refused downstream)
        return np.logaddexp(np.log1p(-self.rho), np.log(self.rho * self.lam) + (1.0 - self.lam) * z)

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
        self.k = 0.0 if self.rho is not None else float(np.quantile(z, self.drift_quantile))
        self.h = 0.0
        peaks = episode_peaks(self, z, episode, t)
        self.clean_episodes = len(peaks)
        if len(peaks) < MIN_EPISODES:
            logger.warning("per-agent CUSUM calibrated on %d clean episodes (fewer than %d)", len(peaks),
                           MIN_EPISODES)
        self.h = budget_threshold(peaks, self.alpha, self.confidence)
        return self

    def choose_increment(self, clean: tuple, attacked: tuple, drifts=DRIFT_GRID_AGENT,
                         mixtures=MIXTURE_GRID) -> AgentCusum:
        """Refits with each drift quantile of ``drifts`` and each (rho, lam) of ``mixtures`` on ``clean`` =
        (c, episode, t) validation rows and keeps the candidate detecting most ``attacked`` = (c, episode, t,
        y[, group]) episodes at or after their first override with a median delay <= MAX_DELAY in every group
        (ties: the earlier median alarm)."""
        candidates = [{"rho": None, "lam": None, "drift_quantile": q} for q in drifts]
        candidates += [{"rho": rho, "lam": lam, "drift_quantile": None} for rho, lam in mixtures]
        return choose(self, clean, attacked, candidates, MAX_DELAY)

    def choose_drift(self, clean: tuple, attacked: tuple, grid=DRIFT_GRID_AGENT) -> AgentCusum:
        """Refits with each drift quantile of ``grid`` on ``clean`` = (c, episode, t) validation rows and keeps
        the one detecting most ``attacked`` = (c, episode, t, y) episodes at or after their first override
        (ties: the earlier median alarm)."""
        return choose_drift(self, clean, attacked, grid)

    def alarms(self, c: np.ndarray, episode: np.ndarray, t: np.ndarray) -> dict[int, int]:
        """Episode -> the step of its one alarm (the first row whose value exceeds h: the rows ``crossings``
        finds, vectorised)."""
        values, order = agent_paths(self.k, self.surprisal(c), episode, t)
        out: dict[int, int] = {}
        for row in order[values > self.h].tolist():
            out.setdefault(int(episode[row]), int(t[row]))
        return out

    def state(self) -> dict:
        return {"kind": self.kind, "base": self.base, "agents": [int(a) for a in self.agents], "k": self.k,
                "h": self.h, "drift_quantile": self.drift_quantile, "alpha": self.alpha, "z_cap": self.z_cap,
                "clean_episodes": self.clean_episodes, "rho": self.rho, "lam": self.lam,
                "confidence": self.confidence}


def agent_paths(k: float, z: np.ndarray, episode: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(max_i S_i,t of every row, the rows' order by (episode, t)) with drift ``k``: the recursion of
    :meth:`AgentCusum.advance` vectorised over episodes, one step position at a time (episodes of any
    lengths, rows in any order). Offline calibration runs this; live and ``alarms`` run ``crossings``."""
    order = np.lexsort((t, episode))
    ep = np.asarray(episode)[order]
    starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
    lengths = np.diff(np.r_[starts, len(ep)])
    zs = np.asarray(z, np.float64)[order]
    values = np.empty(len(ep))
    state = np.zeros((len(starts), zs.shape[1]))
    for j in range(int(lengths.max()) if len(lengths) else 0):
        live = np.flatnonzero(lengths > j)
        rows = starts[live] + j
        state[live] = np.maximum(0.0, state[live] + zs[rows] - k)
        values[rows] = state[live].max(axis=1)
    return values, order


def episode_peaks(seq, z: np.ndarray, episode: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per episode max_t of the statistic's value (h = inf: no episode stops at an alarm)."""
    values, order = agent_paths(seq.k, z, episode, t)
    ep = np.asarray(episode)[order]
    starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
    return np.maximum.reduceat(values, starts) if len(values) else np.zeros(0)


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
