"""k-nearest-neighbour vote over labelled windows (supervised: clean + attacked data).

The score is the share of overridden windows among the ``k`` nearest training windows, found in a
``dims``-dimensional PCA projection of a ``memory``-row seeded subsample of the flattened, normalised windows
(the projection and the subsample keep queries fast enough for a stream; the saved model holds the subsample,
so ``memory`` also sets its size on disk).
"""

from __future__ import annotations

from sklearn.decomposition import PCA
from sklearn.neighbors import KNeighborsClassifier
from sklearn.pipeline import make_pipeline

from marlguard.detector.models.params import positive_int
from marlguard.detector.models.sklearn_base import FlatSklearn


class KNN(FlatSklearn):
    """k-nearest-neighbour vote over labelled windows, in a ``dims``-dimensional PCA projection of a
    ``memory``-row subsample (the projection and subsample keep queries fast enough for a stream)."""

    name = "knn"
    param_rules = {"k": positive_int(), "dims": positive_int(), "memory": positive_int()}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, k: int = 15, dims: int = 32,
                 memory: int = 20_000):
        super().__init__(env, window, seed)
        self.k, self.dims, self.memory = k, dims, memory

    @property
    def max_train(self) -> int:  # the rows it learns from and keeps: FlatSklearn's subsample
        return self.memory

    def _estimator(self):
        return make_pipeline(PCA(self.dims, random_state=self.seed), KNeighborsClassifier(self.k))
