"""Random Forest classifier of windows (supervised: clean + attacked data).

It learns p(overridden | window) from labelled windows of clean and attacked episodes, over the flattened,
normalised window; the score is the forest's probability. Few depth-capped trees keep scoring cheap enough
for a stream.
"""

from __future__ import annotations

from sklearn.ensemble import RandomForestClassifier

from marlguard.detector.models.params import positive_int
from marlguard.detector.models.sklearn_base import FlatSklearn


class RandomForest(FlatSklearn):
    """Random Forest classifier of windows: learns which windows of clean and attacked episodes were
    overridden. ``trees`` depth-capped trees keep scoring cheap."""

    name = "random_forest"
    param_rules = {"trees": positive_int(), "depth": positive_int()}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, trees: int = 40, depth: int = 14):
        super().__init__(env, window, seed)
        self.trees, self.depth = trees, depth

    def _estimator(self):
        return RandomForestClassifier(self.trees, max_depth=self.depth, min_samples_leaf=4, n_jobs=1,
                                      random_state=self.seed)
