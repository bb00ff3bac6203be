"""Gumbel-softmax relaxation of the 5-way action distribution (Jang et al. 2017; Maddison et al. 2017).

A policy's logits z define pi(a|o) = softmax(z) over the primitives (no-op, -x, +x, -y, +y). Exploration and
the MADDPG actor gradient use the relaxed sample

    g_k ~ Gumbel(0, 1) = -log(-log U),  U ~ U(0, 1)
    y   = softmax((z + g) / tau)

which is differentiable in z (reparameterisation) and, executed as a continuous force, is a valid mpe2
action in [0, 1]^5. At tau -> 0 it becomes a one-hot sample of pi.
"""

from __future__ import annotations

import numpy as np
import torch

_EPS = 1e-20


def gumbel_noise_like(z: torch.Tensor) -> torch.Tensor:
    """Standard Gumbel noise with the shape, dtype and device of ``z``."""
    u = torch.rand_like(z)
    return -torch.log(-torch.log(u + _EPS) + _EPS)


def gumbel_softmax(z: torch.Tensor, tau: float = 1.0) -> torch.Tensor:
    """y = softmax((z + g) / tau), g ~ Gumbel(0, 1): a differentiable relaxed sample of softmax(z)."""
    return torch.softmax((z + gumbel_noise_like(z)) / tau, dim=-1)


def gumbel_softmax_np(z: np.ndarray, rng: np.random.Generator, tau: float = 1.0) -> np.ndarray:
    """The same relaxed sample in numpy (for acting in many worlds without building a graph)."""
    g = -np.log(-np.log(rng.random(z.shape) + _EPS) + _EPS)
    y = (z + g) / tau
    y = y - y.max(axis=-1, keepdims=True)
    e = np.exp(y)
    return e / e.sum(axis=-1, keepdims=True)


def softmax_np(z: np.ndarray, tau: float = 1.0) -> np.ndarray:
    """softmax(z / tau) over the last axis, numerically stable."""
    y = np.asarray(z, dtype=np.float64) / tau
    y = y - y.max(axis=-1, keepdims=True)
    e = np.exp(y)
    return e / e.sum(axis=-1, keepdims=True)
