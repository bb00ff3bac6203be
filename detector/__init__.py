"""marlguard.detector: features, models, training, offline scoring, the live service, Rerun recordings.

Importing it registers every model family in ``base.REGISTRY``.
"""

from marlguard.detector.models import (  # noqa: F401  (registration)
    action_only,
    ensemble,
    nets,
    online_linear,
    online_river,
    predictive,
    sklearn_models,
)
from marlguard.detector.models.base import REGISTRY, Detector, ModelLoadError, load_model

__all__ = ["REGISTRY", "Detector", "ModelLoadError", "load_model"]
