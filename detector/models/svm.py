"""An RBF-kernel SVM of windows, approximated to keep up with a stream (supervised: clean + attacked data).

The kernel k(u, v) = exp(-gamma ||u - v||^2) is approximated by a Nystroem feature map of ``components``
landmarks, under a linear SVM (hinge loss, C = ``c``) that learns the overridden/normal boundary from
labelled flattened windows; the score is the signed margin

    f(x) = sum_j k(x, l_j) v_j + b,   v = N^T w,

with l_j the landmarks, N the Nystroem normalisation and (w, b) the linear SVM: the pipeline's
decision function k(x, L) N^T w + b with N^T w folded into one vector at load (one matrix-vector product
instead of a 300 x 300 matrix product per window; ``fast = False`` scores with the pipeline itself).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from sklearn.kernel_approximation import Nystroem
from sklearn.metrics.pairwise import pairwise_kernels
from sklearn.pipeline import make_pipeline
from sklearn.svm import LinearSVC

from marlguard.detector.models.params import positive_int, positive_real
from marlguard.detector.models.sklearn_base import FlatSklearn, flatten


class SVM(FlatSklearn):
    """RBF-kernel SVM, approximated: a Nystroem map of ``components`` landmarks, then a linear SVM. Learns
    the overridden/normal boundary from labelled windows; the score is the signed margin."""

    name = "svm"
    max_train = 60_000
    score_method = "decision_function"
    param_rules = {"components": positive_int(), "c": positive_real()}
    fast: ClassVar[bool] = True  # the folded decision function of the module docstring (False: the pipeline's)

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, components: int = 300, c: float = 1.0):
        super().__init__(env, window, seed)
        self.components, self.c = components, c

    def _estimator(self):
        return make_pipeline(Nystroem(gamma=None, n_components=self.components, random_state=self.seed),
                             LinearSVC(C=self.c, random_state=self.seed))

    def _score(self, x, mask) -> np.ndarray:
        if not self.fast:
            return super()._score(x, mask)
        nystroem, svc = self.estimator_.steps[0][1], self.estimator_.steps[-1][1]
        if getattr(self, "folded_", None) is None or self.folded_[0] is not svc:
            self.folded_ = (svc, nystroem.normalization_.T @ svc.coef_[0], float(svc.intercept_[0]))
        _, v, b = self.folded_
        k = pairwise_kernels(flatten(self.norm_, x, mask), nystroem.components_, metric=nystroem.kernel,
                             filter_params=True, **nystroem._get_kernel_params())
        return k @ v + b
