"""Attacks on one compromised agent, and their registry (``make_attack`` by name).

``ATTACKS`` lists every attack by name in a fixed order (sweeps and evaluations run them in it); its
classes are imported when first looked up, so listing the names is cheap. A new attack is one file and
one line here; a third party registers its own class with ``ATTACKS[cls.name] = cls``.
"""

from __future__ import annotations

from marlguard.generator.attacks.base import SETTINGS, Attack, NoAttack, StepView, default_compromised
from marlguard.generator.attacks.registry import Registry
from marlguard.generator.attacks.thresholded import Thresholded

ATTACKS = Registry({
    "none": "base:NoAttack",
    "random": "random_timed:RandomlyTimed",
    "timed": "strategic:StrategicallyTimed",
    "counterfactual": "counterfactual:Counterfactual",
    "planned": "planned:Planned",
    "stealthy": "stealthy:Stealthy",
    "adversarial": "adversarial:AdversarialPolicy",
    "matched": "matched:Matched",
    "oracle": "oracle:RolloutOracle",
})


def make_attack(name: str, rate: float = 0.0, setting: str = "white", compromised: int | None = None,
                **options) -> Attack:
    """An attack by registry name (``options``: e.g. ``threshold``, stealthy's ``epsilon``); a clear error
    for an unknown one."""
    cls = ATTACKS.get_class(name)
    return cls(rate=rate, setting="white" if cls.clean else setting, compromised=compromised, **options)


def attack_options(adversary_dir: str | None = None) -> dict[str, dict]:
    """Per-attack ``make_attack`` options from the command-line flags (``--adversary DIR``)."""
    return {"adversarial": {"policy_dir": adversary_dir}} if adversary_dir else {}


def __getattr__(name: str):
    """The registered classes by class name (``from marlguard.generator.attacks import Stealthy``), imported
    on first use."""
    registered = ATTACKS.class_names().get(name)
    if registered is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return ATTACKS[registered]


__all__ = ["ATTACKS", "SETTINGS", "AdversarialPolicy", "Attack", "Counterfactual", "Matched", "NoAttack", "Planned",
           "RandomlyTimed", "RolloutOracle", "StepView", "Stealthy", "StrategicallyTimed", "Thresholded", "attack_options",
           "default_compromised", "make_attack"]
