"""marlguard.detector: features, models, training, offline scoring, the live service, Rerun recordings.

Importing it registers every model family in ``base.REGISTRY``.
"""

from . import action_only, ensemble, models_nets, models_sklearn, online_linear, online_river, predictive  # noqa: F401  (registration)
from .base import REGISTRY, Detector, ModelLoadError, load_model

__all__ = ["REGISTRY", "Detector", "ModelLoadError", "load_model"]
