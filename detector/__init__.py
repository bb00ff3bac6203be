"""marlguard.detector: features, models, training, offline scoring, the live service, Rerun recordings.

``REGISTRY`` (every detector model by name) imports no model until one is asked for; ``Detector``,
``ModelLoadError`` and ``load_model`` are imported on first use too, so importing this package costs nothing
(``marlguard --help`` imports neither torch nor scikit-learn).
"""

from __future__ import annotations

import importlib

from marlguard.detector.models.registry import REGISTRY

_LAZY = {"Detector": "marlguard.detector.models.base", "ModelLoadError": "marlguard.detector.models.base",
         "NotFittedError": "marlguard.detector.models.base", "load_model": "marlguard.detector.models.base"}

__all__ = ["REGISTRY", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
