"""The registry of detector models, from which every list of models is derived.

``REGISTRY`` maps a model's name to its class. The built-in models are known by name and by the module that
defines them (``BUILTIN``), and a module is imported (with torch, scikit-learn or river) only when its class is
asked for: listing the names (``sorted(REGISTRY)``, ``name in REGISTRY``, a command's ``--help``) imports
nothing but this file. A new model is its own file in this package plus one line in ``BUILTIN``; a third
party's model is registered at run time with ``REGISTRY[cls.name] = cls`` (or :func:`register`).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, MutableMapping

PACKAGE = "marlguard.detector.models"

# name -> "module:Class", the module relative to PACKAGE; the class's ``name`` must be the key.
BUILTIN = {
    "action_only": "action_only:ActionOnly",
    "binary_lstm": "binary_lstm:BinaryLSTM",
    "dense": "dense:Dense",
    "ensemble": "ensemble:Ensemble",
    "knn": "knn:KNN",
    "likelihood": "likelihood:Likelihood",
    "online_hst": "online_hst:OnlineHST",
    "online_linear": "online_linear:OnlineLinear",
    "policy_check": "policy_check:PolicyCheck",
    "predictive_lstm": "predictive_lstm:PredictiveLSTM",
    "random_forest": "random_forest:RandomForest",
    "svm": "svm:SVM",
}

# What `marlguard fit` trains when no --models is given (and what the shipped model sets hold).
DEFAULT_MODELS = ("ensemble",)


class Registry(MutableMapping):
    """name -> detector class; classes known by module path are imported on first access."""

    def __init__(self, lazy: dict[str, str]):
        self._lazy = dict(lazy)
        self._classes: dict[str, type] = {}

    def __getitem__(self, name: str) -> type:
        if name not in self._classes:
            if name not in self._lazy:
                raise KeyError(name)
            self._classes[name] = _import(name, self._lazy[name])
        return self._classes[name]

    def __setitem__(self, name: str, cls: type) -> None:
        if getattr(cls, "name", None) != name:
            raise ValueError(f"a detector class registered as {name!r} must have name = {name!r}, not "
                             f"{getattr(cls, 'name', None)!r}")
        self._classes[name] = cls

    def __delitem__(self, name: str) -> None:
        if name not in self:
            raise KeyError(name)
        self._lazy.pop(name, None)
        self._classes.pop(name, None)

    def __contains__(self, name: object) -> bool:  # without importing anything
        return name in self._lazy or name in self._classes

    def __iter__(self) -> Iterator[str]:
        yield from self._lazy
        yield from (name for name in self._classes if name not in self._lazy)

    def __len__(self) -> int:
        return len(self._lazy.keys() | self._classes.keys())


def _import(name: str, where: str) -> type:
    module, _, attr = where.partition(":")
    cls = getattr(importlib.import_module(f"{PACKAGE}.{module}"), attr)
    if cls.name != name:
        raise ValueError(f"{PACKAGE}.{module}.{attr} is registered as {name!r} but is named {cls.name!r}")
    return cls


REGISTRY = Registry(BUILTIN)


def register(cls: type) -> type:
    """Registers a detector class under its ``name`` (usable as a class decorator)."""
    REGISTRY[cls.name] = cls
    return cls


def model_names() -> list[str]:
    """Every registered model's name, sorted (imports no model)."""
    return sorted(REGISTRY)
