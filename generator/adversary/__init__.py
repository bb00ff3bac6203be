"""The adversarial policy of the compromised agent: its network, training grounds (white-box: the true world
and reward; black-box: imagined in the attacker's learned models with a surrogate objective), PPO, storage.

Names are imported on first use, so reading ``PPOConfig``'s defaults (the command line does) costs no torch.
"""

from importlib import import_module

_HOME = {"AdversaryNet": "policy", "PPOConfig": "config", "AdversaryLoadError": "store",
         "load": "store", "save": "store", "shipped_dir": "store", "train": "training"}


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f".{_HOME[name]}", __name__), name)


__all__ = sorted(_HOME)
