"""The behavioural-cloning replica of every agent's policy (paper Fig. 2): a multi-head LSTM.

Input for agent j at step t: its window of the last W observations (W = 4 as the paper: three previous
steps and the current one), each normalised with agent j's mean and standard deviation fitted on the
reconnaissance data, zero-padded to the largest observation size, with a validity flag and the one-hot
agent id e_j. A shared trunk of two LSTM layers reads it; head j adds one LSTM layer and a dense
softmax layer:

    pi_j(a | o_{t-W+1..t}^j) = softmax(Dense_j(LSTM_j(LSTM_trunk(x))_t))

Each head sees its own agent's observations only, because that is all the true policy pi_j(a|o_j) reads
(and all an attacker's ``probs(t, obs_m)`` receives). The normalisation lives inside the module as buffers,
so it is saved with the weights and applied identically at training and attack time.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

STD_FLOOR = 1e-6  # a feature constant over the recon data (spread's silent comm channel) is centred only


def fit_scale(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) over every axis but the last; std = 1 where the feature never varies."""
    flat = np.asarray(x, dtype=np.float64).reshape(-1, x.shape[-1])
    mean, std = flat.mean(axis=0), flat.std(axis=0)
    return mean.astype(np.float32), np.where(std > STD_FLOOR, std, 1.0).astype(np.float32)


class BCNet(nn.Module):
    """pi_j(a | window of o^j) for every agent j of one environment."""

    def __init__(self, obs_sizes: tuple[int, ...], hidden: int = 48, head_hidden: int = 24):
        super().__init__()
        self.obs_sizes = tuple(int(d) for d in obs_sizes)
        n, d = len(self.obs_sizes), max(self.obs_sizes)
        self.pad = d
        self.register_buffer("mean", torch.zeros(n, d))
        self.register_buffer("std", torch.ones(n, d))
        self.trunk = nn.LSTM(d + 1 + n, hidden, num_layers=2, batch_first=True)
        self.heads = nn.ModuleList(nn.LSTM(hidden, head_hidden, batch_first=True) for _ in range(n))
        self.outs = nn.ModuleList(nn.Linear(head_hidden, 5) for _ in range(n))

    def fit_normaliser(self, obs: list[np.ndarray]) -> None:
        """Per-agent (mean, std) of the reconnaissance observations ``obs[j]`` (..., obs_j)."""
        for j, o in enumerate(obs):
            m, s = fit_scale(o)
            self.mean[j].zero_()
            self.std[j].fill_(1.0)
            self.mean[j, : len(m)] = torch.from_numpy(m)
            self.std[j, : len(s)] = torch.from_numpy(s)

    def features(self, j: int, win: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """(M, W, pad + 1 + N) trunk input from raw windows (M, W, obs_j) and validity (M, W)."""
        d = self.obs_sizes[j]
        if win.shape[-1] != d:
            raise ValueError(f"agent {j} window has {win.shape[-1]} observation values, expected {d}")
        z = (win - self.mean[j, :d]) / self.std[j, :d]
        v = valid.to(z.dtype).unsqueeze(-1)
        m, w = win.shape[:2]
        ids = torch.zeros(m, w, len(self.obs_sizes))
        ids[..., j] = 1.0
        return torch.cat([z * v, torch.zeros(m, w, self.pad - d), v, ids], dim=-1)

    def logits(self, batches: list[tuple[int, torch.Tensor, torch.Tensor]]) -> list[torch.Tensor]:
        """Logits (M_k, 5) for each (agent j, raw windows, valid); the trunk runs once over all of them."""
        x = torch.cat([self.features(j, w, v) for j, w, v in batches])
        h, _ = self.trunk(x)
        out, start = [], 0
        for j, w, _ in batches:
            hj, _ = self.heads[j](h[start: start + len(w)])
            out.append(self.outs[j](hj[:, -1]))
            start += len(w)
        return out

    @torch.no_grad()
    def probs(self, batches: list[tuple[int, np.ndarray, np.ndarray]]) -> list[np.ndarray]:
        """pi_j (M_k, 5) float64 for numpy (agent j, raw windows, valid) batches."""
        ts = [(j, torch.from_numpy(np.ascontiguousarray(w, np.float32)), torch.from_numpy(np.asarray(v)))
              for j, w, v in batches]
        return [torch.softmax(z.double(), dim=-1).numpy() for z in self.logits(ts)]

    @torch.no_grad()
    def probs_continued(self, batches: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                        k: int) -> list[np.ndarray]:
        """pi_j (k B, 5) for windows that share a prefix: each item (agent j, prefix windows (B, P, obs_j),
        prefix valid (B, P), suffixes (k B, S, obs_j) k-major, suffix valid (k B, S)). The LSTMs run over
        the prefix once and continue from its state k times: the same answer as ``probs`` on the joined
        windows (to float rounding), a fraction of the work when P is most of the window."""
        t = [(j, torch.from_numpy(np.ascontiguousarray(pw, np.float32)), torch.from_numpy(np.asarray(pv)),
              torch.from_numpy(np.ascontiguousarray(sw, np.float32)), torch.from_numpy(np.asarray(sv)))
             for j, pw, pv, sw, sv in batches]
        sizes = [len(pw) for _, pw, _, _, _ in t]
        trunk_state, head_states = None, [None] * len(t)
        if t[0][1].shape[1] > 0:
            h, trunk_state = self.trunk(torch.cat([self.features(j, pw, pv) for j, pw, pv, _, _ in t]))
            start = 0
            for n, (j, *_rest) in enumerate(t):
                _, st = self.heads[j](h[start: start + sizes[n]])
                head_states[n] = tuple(x.repeat(1, k, 1) for x in st)
                start += sizes[n]
            # k-major suffix rows: row r of agent block n continues prefix row r mod B_n
            trunk_state = tuple(torch.cat([x[:, a: a + b].repeat(1, k, 1) for a, b in zip(
                np.cumsum([0, *sizes[:-1]]), sizes, strict=True)], dim=1) for x in trunk_state)
        h, _ = self.trunk(torch.cat([self.features(j, sw, sv) for j, _, _, sw, sv in t]), trunk_state)
        out, start = [], 0
        for n, (j, _, _, sw, _) in enumerate(t):
            hj, _ = self.heads[j](h[start: start + len(sw)], head_states[n])
            out.append(torch.softmax(self.outs[j](hj[:, -1]).double(), dim=-1).numpy())
            start += len(sw)
        return out
