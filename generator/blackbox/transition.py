"""The learned transition model: the next joint observation from the current one and the joint action.

With s_t = (o_t^1, ..., o_t^N) the concatenated observations, the model predicts the change

    s_{t+1} = s_t + sigma_out * f([ (s_t, s_t - s_{t-1}, a_t^1..a_t^N) - mu_in ] / sigma_in) + mu_out

with f a 2-hidden-layer MLP. The previous step's change s_t - s_{t-1} stands in for the velocities that
deception's observations leave out (0 at an episode's first step: agents start at rest). Input and output
normalisation are fitted on the reconnaissance data and kept as buffers, saved with the weights.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from marlguard.generator.blackbox.bc_model import fit_scale


class TransitionNet(nn.Module):
    """s_{t+1} ~ T(s_t, s_{t-1}, a_t) for one environment's joint observation and action."""

    def __init__(self, obs_sizes: tuple[int, ...], hidden: int = 96):
        super().__init__()
        self.obs_sizes = tuple(int(d) for d in obs_sizes)
        j, n = sum(self.obs_sizes), len(self.obs_sizes)
        n_in = 2 * j + 5 * n
        self.register_buffer("in_mean", torch.zeros(n_in))
        self.register_buffer("in_std", torch.ones(n_in))
        self.register_buffer("out_mean", torch.zeros(j))
        self.register_buffer("out_std", torch.ones(j))
        self.net = nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, j))

    @staticmethod
    def inputs(s: np.ndarray, s_prev: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """(M, 2J + 5N) raw inputs from joint obs (M, J), previous joint obs (M, J), actions (M, N, 5)."""
        a = np.asarray(actions, np.float32).reshape(len(s), -1)
        return np.concatenate([s, s - s_prev, a], axis=1).astype(np.float32)

    def fit_normaliser(self, x: np.ndarray, delta: np.ndarray) -> None:
        for (m, s), (bm, bs) in ((fit_scale(x), (self.in_mean, self.in_std)),
                                 (fit_scale(delta), (self.out_mean, self.out_std))):
            bm.copy_(torch.from_numpy(m))
            bs.copy_(torch.from_numpy(s))

    def normalised_delta(self, x: torch.Tensor) -> torch.Tensor:
        """f(normalised input): the predicted change in normalised units (what training fits)."""
        return self.net((x - self.in_mean) / self.in_std)

    @torch.no_grad()
    def predict(self, s: np.ndarray, s_prev: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The predicted next joint observation (M, J) float32."""
        x = torch.from_numpy(self.inputs(s, s_prev, actions))
        d = self.normalised_delta(x) * self.out_std + self.out_mean
        return (torch.from_numpy(np.asarray(s, np.float32)) + d).numpy()

    def split(self, s: np.ndarray) -> list[np.ndarray]:
        """Per-agent observations from joint ones (..., J)."""
        return np.split(s, np.cumsum(self.obs_sizes)[:-1], axis=-1)
