"""k-nearest-neighbour vote over labelled windows (supervised: clean + attacked data).

The score is the share of overridden windows among the ``k`` nearest training windows, found in a
``dims``-dimensional PCA projection of a ``memory``-row seeded subsample of the flattened, normalised windows
(the projection and the subsample keep queries fast enough for a stream; the saved model holds the subsample,
so ``memory`` also sets its size on disk). Scoring finds the neighbours with detector/models/knn_index.py
(exact: the reference's votes, rows it cannot vouch for scored by scikit-learn itself); ``fast = False`` is
scikit-learn's brute force alone.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from sklearn.decomposition import PCA
from sklearn.neighbors import KNeighborsClassifier
from sklearn.pipeline import make_pipeline

from marlguard.detector.models.knn_index import KnnIndex
from marlguard.detector.models.params import positive_int
from marlguard.detector.models.sklearn_base import FlatSklearn, flatten


class KNN(FlatSklearn):
    """k-nearest-neighbour vote over labelled windows, in a ``dims``-dimensional PCA projection of a
    ``memory``-row subsample (the projection and subsample keep queries fast enough for a stream)."""

    name = "knn"
    param_rules = {"k": positive_int(), "dims": positive_int(), "memory": positive_int()}
    fast: ClassVar[bool] = True  # neighbours from KnnIndex (False: scikit-learn's search alone)

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, k: int = 15, dims: int = 32,
                 memory: int = 20_000):
        super().__init__(env, window, seed)
        self.k, self.dims, self.memory = k, dims, memory

    @property
    def max_train(self) -> int:  # the rows it learns from and keeps: FlatSklearn's subsample
        return self.memory

    def _estimator(self):
        return make_pipeline(PCA(self.dims, random_state=self.seed), KNeighborsClassifier(self.k))

    def _score(self, x, mask) -> np.ndarray:
        if not self.fast:
            return super()._score(x, mask)
        pca, knn = self.estimator_.steps[0][1], self.estimator_.steps[-1][1]
        if getattr(self, "index_", None) is None or self.index_[0] is not knn:
            self.index_ = (knn, KnnIndex(knn._fit_X, knn._y, knn.n_neighbors))
        z = pca.transform(flatten(self.norm_, x, mask))
        share, doubt = self.index_[1].vote(z)
        if doubt.any():
            share[doubt] = knn.predict_proba(z[doubt])[:, 1]
        return share
