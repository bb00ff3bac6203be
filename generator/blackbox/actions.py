"""Reading pi(a|o) back out of executed actions, as a black-box attacker must.

The attacker sees executed 5-vectors, not policy values. Every team here executes a = min(1, k pi(a|o))
elementwise for some gain k >= 1 (k = 1: the probability vector itself; a one-hot action is the k = 1 case
with pi one-hot), so the attacker fits the one unknown, k, from the actions alone: an unclipped vector
(max a < 1) sums to exactly k, so

    k = median { sum_a a  :  max_a a < 1 }        (k = 1 when every vector is clipped and sums to <= 1)

and inverts the map: pi_a = a_a / k on unclipped components; the clipped ones (pi_a >= 1/k) share the
remainder 1 - sum_unclipped / k equally. With k <= 2 at most two components can clip, and two only at
pi = (1/2, 1/2), so the inversion is exact for the shipped teams (float32 rounding aside).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CLIP = 1.0 - 1e-6  # a component at or above this counts as clipped at 1


@dataclass(frozen=True)
class ActionCodec:
    """The execution map a = min(1, gain * pi) and its inverse."""

    gain: float = 1.0

    @classmethod
    def fit(cls, actions: np.ndarray) -> ActionCodec:
        """Fit the gain from executed actions (..., 5)."""
        a = np.asarray(actions, dtype=np.float64).reshape(-1, 5)
        if a.size == 0 or not np.isfinite(a).all() or (a < -1e-6).any():
            raise ValueError("action codec: actions must be a non-empty finite array of non-negative 5-vectors")
        free = a.max(axis=1) < CLIP
        sums = a[free].sum(axis=1) if free.any() else a.sum(axis=1)
        return cls(gain=float(max(1.0, np.median(sums))))

    def decode(self, actions: np.ndarray) -> np.ndarray:
        """pi(a|o) (..., 5) float64 from executed actions (..., 5)."""
        a = np.clip(np.asarray(actions, dtype=np.float64), 0.0, 1.0)
        clipped = a >= CLIP
        p = np.where(clipped, 0.0, a / self.gain)
        rest = np.clip(1.0 - p.sum(axis=-1, keepdims=True), 0.0, None)
        n_clipped = clipped.sum(axis=-1, keepdims=True)
        p = np.where(clipped, rest / np.maximum(n_clipped, 1), p)
        return p / np.maximum(p.sum(axis=-1, keepdims=True), 1e-12)

    def encode(self, probs: np.ndarray) -> np.ndarray:
        """Executed actions (..., 5) float32 = min(1, gain * pi)."""
        return np.clip(self.gain * np.asarray(probs, dtype=np.float64), 0.0, 1.0).astype(np.float32)
