"""The predictive LSTM: a model of normal behaviour, learnt from clean episodes only.

For each agent i it learns p_i(a_t^i | o_{t-W+1..t}) — the distribution of the agent's executed action
given the window of joint observations (no actions) — with a shared LSTM trunk and one softmax head per
agent (as the behavioural-cloning model of the paper's Fig. 2). Its surprise at step t is

    surprise_i = H(a_t^i, p_i) - H(a_t^i) = KL(a_t^i || p_i) = sum_k a_k (log a_k - log p_ik),

the cross-entropy of the executed action vector less that vector's own entropy: for one-hot actions it is
exactly the cross-entropy; for soft (probability-vector) actions removing H(a) removes the part of the
cross-entropy that only says how decided the agent was. score = max_i surprise_i; the attributed agent is
argmax_i surprise_i over the monitored (good) agents only, nobody on a tie (detector/models/blame.py).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from marlguard.detector.features import Normalizer
from marlguard.detector.models.blame import blame
from marlguard.detector.models.torch_base import TorchDetector, as_sequence
from marlguard.streams.envspec import ACTION_DIM

EPS = 1e-6


class _PredictiveNet(nn.Module):
    def __init__(self, n_in: int, hidden: int, n_agents: int):
        super().__init__()
        self.n_agents = n_agents
        self.trunk = nn.LSTM(n_in, hidden, num_layers=2, batch_first=True)
        # Per-agent heads on the trunk's last state: small MLPs, not LSTMs; LSTM heads cost 2.5x the
        # compute for no measured gain, and the live detector's budget is microseconds per step.
        self.heads = nn.ModuleList(nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, ACTION_DIM))
                                   for _ in range(n_agents))

    def forward(self, seq):
        h, _ = self.trunk(seq)
        last = h[:, -1]
        return torch.stack([head(last) for head in self.heads], dim=1)  # (R, N, 5)


class PredictiveLSTM(TorchDetector):
    name = "predictive_lstm"
    attributes_agent = True
    sequential_rank = 1  # per-step surprise under a model of normal behaviour: what CUSUM accumulates best

    @property
    def n_obs(self) -> int:
        return sum(self.spec_.obs_sizes)

    def _build(self):
        return _PredictiveNet(self.n_obs + 1, self.hidden, self.spec_.n_agents)

    def _split(self, x, mask):
        """(observation windows as a sequence, the actions at t as distributions (R, N, 5)).

        Executed vectors are normalised to sum to one: one-hot and softmax actions are unchanged, and a
        team that executes a scaled vector (deception's min(1, 2 pi)) is compared on the same footing.
        """
        obs = x[..., : self.n_obs]
        actions = x[:, -1, self.n_obs :].reshape(len(x), self.spec_.n_agents, ACTION_DIM).astype(np.float64)
        actions /= np.maximum(actions.sum(-1, keepdims=True), EPS)
        return as_sequence(self.norm_, obs, mask), torch.from_numpy(actions.astype(np.float32))

    def _fit(self, x, mask, y, clean) -> None:
        x, mask = x[clean], mask[clean]
        self.norm_ = Normalizer().fit(x[mask > 0][:, : self.n_obs])
        seq, actions = self._split(x, mask)
        self._train(seq, actions)

    def _loss(self, logits, actions):
        return -(actions * torch.log_softmax(logits, -1)).sum(-1).mean()

    @torch.no_grad()
    def surprises(self, x, mask) -> np.ndarray:
        """(R, N) KL(a_t^i || p_i) for every agent."""
        self._check_fitted()
        seq, actions = self._split(np.asarray(x, np.float32), np.asarray(mask, np.float32))
        out = []
        for k in range(0, len(seq), self.score_batch):
            logp = torch.log_softmax(self.net_(seq[k:k + self.score_batch]).double(), -1)
            a = actions[k:k + self.score_batch].double()
            out.append((a * (torch.log(a.clamp_min(EPS)) - logp)).sum(-1))
        return torch.cat(out).numpy() if out else np.zeros((0, self.spec_.n_agents))

    def _score(self, x, mask) -> np.ndarray:
        return self.surprises(x, mask).max(axis=1)

    def score_and_attribute(self, x, mask) -> tuple[np.ndarray, np.ndarray]:
        """(max_i surprise_i, the monitored agent whose action surprised most, NO_AGENT on a tie)."""
        s = self.surprises(x, mask)
        good = list(self.spec_.good_agents)
        return s.max(axis=1), blame(s[:, good], good)
