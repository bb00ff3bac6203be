"""The white-box reference R_t: how likely each executed action was under the team's own policy, computed in
the lab, which holds the team (issue 14, "Definitions"; a yardstick beside every model, not a ceiling).

Monitored agents M are the team's good agents (deception's adversary is never scored). With pi_i = the
team's policy of agent i (its torch actors) at the logged observation o_i,t and a_i,t the executed action:

    sampled   u_i,t = sum_k pi_i(k | o_i,t) 1[pi_i(k | o_i,t) <= pi_i(a_i,t | o_i,t)],  s_i,t = -log u_i,t,
              R_t = max_i s_i,t = -log min_i u_i,t        (a_i,t = e_k, the one-hot it executed)
    soft      s_i,t = || a_i,t - min(1, g pi_i(. | o_i,t)) ||_1 (the team's execution map), R_t = max_i s_i,t

and beside it
    raw       max_i -sum_k abar_i,t(k) log pi_i(k | o_i,t),  abar = a / sum(a)   (sampled: max_i -log pi_i(a_i,t),
              the issue's raw policy-likelihood score; soft: the cross-entropy of the executed vector)
    own       s_c,t of the compromised agent c: needs the truth, not attainable by any detector.

``policy_check`` (detector/models/policy_check.py) computes R from an exported ONNX graph instead of the torch
actors; tests hold the two equal to 1e-5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marlguard.streams.envspec import ACTION_DIM

CHUNK = 1 << 16  # rows per forward pass of the team

REFERENCE = "R"
RAW = "raw -log pi"
OWN = "own (needs the truth)"


@dataclass
class ReferenceScores:
    """Per row of a dataset (file order): ``per_agent`` (R, M) s_i,t and ``neg_log_pi`` (R, M), columns in
    the order of ``monitored`` (environment indices of the good agents)."""

    monitored: tuple[int, ...]
    per_agent: np.ndarray
    neg_log_pi: np.ndarray

    @property
    def reference(self) -> np.ndarray:
        return self.per_agent.max(axis=1)

    @property
    def raw(self) -> np.ndarray:
        return self.neg_log_pi.max(axis=1)

    def own(self, compromised: np.ndarray) -> np.ndarray:
        """s_c,t of each row's compromised agent; NaN where it is none of the monitored agents (clean rows)."""
        col_of = np.full(max(self.monitored) + 1, -1)
        col_of[list(self.monitored)] = np.arange(len(self.monitored))
        comp = np.asarray(compromised, np.int64)
        inside = (comp >= 0) & (comp < len(col_of))
        k = np.where(inside, col_of[np.clip(comp, 0, len(col_of) - 1)], -1)
        picked = self.per_agent[np.arange(len(k)), np.maximum(k, 0)]
        return np.where(k >= 0, picked, np.nan)


def agent_scores(pi: np.ndarray, executed: np.ndarray, actions: np.ndarray, execution: str) -> tuple[np.ndarray, np.ndarray]:
    """(s_i,t, -sum abar log pi) of the module docstring for ``pi`` (B, M, 5) float64, the team's executed
    map of it ``executed`` (B, M, 5) and the logged ``actions`` (B, M, 5)."""
    a = np.asarray(actions, np.float64)
    log_pi = np.log(pi)
    share = a / np.maximum(a.sum(axis=-1, keepdims=True), 1e-12)
    cross = -(share * log_pi).sum(axis=-1)
    if execution == "soft":
        return np.abs(a - np.asarray(executed, np.float64)).sum(axis=-1), cross
    k = a.argmax(axis=-1)
    p_a = np.take_along_axis(pi, k[..., None], axis=-1)
    u = np.where(pi <= p_a, pi, 0.0).sum(axis=-1) / pi.sum(axis=-1)  # the most likely action: u = 1 exactly
    return np.maximum(0.0, -np.log(u)), cross


def reference_scores(team, ds, execution: str | None = None) -> ReferenceScores:
    """The reference of every row of dataset ``ds`` under ``execution`` (default: the dataset's own), the
    team's policy run on its logged observations in chunks of CHUNK rows."""
    execution = execution or ds.execution
    spec = ds.spec
    monitored = tuple(spec.good_agents)
    obs = [ds.obs(i) for i in range(spec.n_agents)]
    actions = ds.actions().reshape(len(ds), spec.n_agents, ACTION_DIM)
    per_agent = np.empty((len(ds), len(monitored)))
    neg_log = np.empty((len(ds), len(monitored)))
    for start in range(0, len(ds), CHUNK):
        rows = slice(start, start + CHUNK)
        pi, executed = team.policy([o[rows] for o in obs])
        cols = list(monitored)
        per_agent[rows], neg_log[rows] = agent_scores(pi[:, cols], executed[:, cols], actions[rows][:, cols], execution)
    return ReferenceScores(monitored, per_agent, neg_log)
