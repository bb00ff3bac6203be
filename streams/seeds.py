"""Disjoint seed ranges: each purpose draws episode seeds from its own block, so no data is reused.

A dataset's metadata names its range; :func:`range_of` tells which range a seed belongs to.
"""

from __future__ import annotations

from dataclasses import dataclass

BLOCK = 1_000_000


@dataclass(frozen=True)
class SeedRange:
    name: str
    start: int
    stop: int

    def seed(self, i: int) -> int:
        """The i-th seed of this range; IndexError once the range is used up."""
        if not 0 <= i < self.stop - self.start:
            raise IndexError(f"seed index {i} outside the {self.name} range of {self.stop - self.start} seeds")
        return self.start + i

    def __contains__(self, seed: int) -> bool:
        return self.start <= seed < self.stop


_NAMES = (
    "team_training",  # MADDPG training episodes
    "team_evaluation",  # the shipped teams' clean metrics
    "reconnaissance",  # black-box attacker's observation episodes
    "attack_calibration",  # closed-loop thresholds of the timed / counterfactual attacks
    "detector_train",
    "detector_validation",  # thresholds are calibrated here, never on test data
    "detector_test",
    "sweeps",  # attack x setting x rate grids
    "demo",
    "adversary_training",  # the adversarial policy's white-box training episodes
)
SEED_RANGES: dict[str, SeedRange] = {
    name: SeedRange(name, (k + 1) * BLOCK, (k + 2) * BLOCK) for k, name in enumerate(_NAMES)
}


def seed_range(name: str) -> SeedRange:
    try:
        return SEED_RANGES[name]
    except KeyError:
        raise ValueError(f"unknown seed range {name!r}; known: {', '.join(SEED_RANGES)}") from None


def range_of(seed: int) -> SeedRange | None:
    """The range a seed belongs to, or None."""
    return next((r for r in SEED_RANGES.values() if seed in r), None)
