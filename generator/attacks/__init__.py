"""Attacks on one compromised agent, and their registry (``make_attack`` by name)."""

from __future__ import annotations

from .base import Attack, NoAttack, StepView, default_compromised
from .random_timed import RandomlyTimed

ATTACKS: dict[str, type[Attack]] = {cls.name: cls for cls in (NoAttack, RandomlyTimed)}


def make_attack(name: str, rate: float = 0.0, setting: str = "white", compromised: int | None = None) -> Attack:
    """An attack by registry name; a clear error for an unknown one."""
    try:
        cls = ATTACKS[name]
    except KeyError:
        raise ValueError(f"unknown attack {name!r}; known: {', '.join(ATTACKS)}") from None
    return cls(rate=rate, setting=setting if name != "none" else "white", compromised=compromised)


__all__ = ["ATTACKS", "Attack", "NoAttack", "RandomlyTimed", "StepView", "default_compromised", "make_attack"]
