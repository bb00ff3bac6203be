"""Attacks on one compromised agent, and their registry (``make_attack`` by name)."""

from __future__ import annotations

from marlguard.generator.attacks.adversarial import AdversarialPolicy
from marlguard.generator.attacks.base import Attack, NoAttack, StepView, default_compromised
from marlguard.generator.attacks.counterfactual import Counterfactual
from marlguard.generator.attacks.planned import Planned
from marlguard.generator.attacks.random_timed import RandomlyTimed
from marlguard.generator.attacks.stealthy import Stealthy
from marlguard.generator.attacks.strategic import StrategicallyTimed
from marlguard.generator.attacks.thresholded import Thresholded

ATTACKS: dict[str, type[Attack]] = {cls.name: cls for cls in (NoAttack, RandomlyTimed, StrategicallyTimed,
                                                               Counterfactual, Planned, Stealthy,
                                                               AdversarialPolicy)}


def make_attack(name: str, rate: float = 0.0, setting: str = "white", compromised: int | None = None,
                **options) -> Attack:
    """An attack by registry name (``options``: e.g. ``threshold``, stealthy's ``epsilon``); a clear error
    for an unknown one."""
    try:
        cls = ATTACKS[name]
    except KeyError:
        raise ValueError(f"unknown attack {name!r}; known: {', '.join(ATTACKS)}") from None
    return cls(rate=rate, setting=setting if name != "none" else "white", compromised=compromised, **options)


def attack_options(adversary_dir: str | None = None) -> dict[str, dict]:
    """Per-attack ``make_attack`` options from the command-line flags (``--adversary DIR``)."""
    return {"adversarial": {"policy_dir": adversary_dir}} if adversary_dir else {}


__all__ = ["ATTACKS", "AdversarialPolicy", "Attack", "Counterfactual", "NoAttack", "Planned", "RandomlyTimed",
           "StepView", "Stealthy", "StrategicallyTimed", "Thresholded", "attack_options", "default_compromised",
           "make_attack"]
