"""An attack that wraps another (the lab's attacks on top of the generator's: stopped at the defender's alarm,
or steered by the defender's model set): every attribute is the inner attack's, ``begin`` starts it and then
``on_begin``, ``keyed_by`` keys it and returns the wrapper, so the rollout drives the wrapper as it would the
inner attack."""

from __future__ import annotations

import numpy as np


class AttackProxy:
    def __init__(self, inner):
        self._inner = inner

    def __getattr__(self, name: str):
        return getattr(self._inner, name)

    def keyed_by(self, secret: int) -> AttackProxy:
        self._inner.keyed_by(secret)
        return self

    def begin(self, spec, seeds: np.ndarray, episode_len: int = 25, execution: str | None = None) -> None:
        self._inner.begin(spec, seeds, episode_len, execution=execution)
        self.on_begin(np.asarray(seeds), episode_len)

    def on_begin(self, seeds: np.ndarray, episode_len: int) -> None:
        """What the wrapper sets up per batch of episodes (default: nothing)."""
