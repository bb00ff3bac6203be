"""The world state both environment layers (the mpe2 adapter and the numpy twin) expose and accept.

A state is what fully determines the rest of an episode in mpe2's two scenarios used here: agent positions
and velocities, landmark positions, the target landmark (deception only; -1 in spread) and the step count.
Communication state is always zero (every agent is silent) and landmarks never move, so nothing else exists.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NO_TARGET = -1
"""The target index of a world without one (spread)."""


@dataclass(frozen=True)
class WorldState:
    """One world (arrays ``(N, 2)``, ``(L, 2)``, target an int) or B worlds (a leading ``B`` axis).

    ``agent_pos``/``agent_vel`` float64 in mpe2's agent order, ``landmark_pos`` float64, ``target`` the
    target landmark's index or -1, ``t`` the number of steps taken since reset.
    """

    agent_pos: np.ndarray
    agent_vel: np.ndarray
    landmark_pos: np.ndarray
    target: np.ndarray | int
    t: int = 0

    @property
    def batched(self) -> bool:
        return np.ndim(self.agent_pos) == 3


def as_float64(a, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A float64 copy of ``a`` with the given shape (a clear error otherwise)."""
    arr = np.array(a, dtype=np.float64, copy=True)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr
