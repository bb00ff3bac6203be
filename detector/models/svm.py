"""An RBF-kernel SVM of windows, approximated to keep up with a stream (supervised: clean + attacked data).

The kernel k(u, v) = exp(-gamma ||u - v||^2) is approximated by a Nystroem feature map of ``components``
landmarks, under a linear SVM (hinge loss, C = ``c``) that learns the overridden/normal boundary from
labelled flattened windows; the score is the signed margin.
"""

from __future__ import annotations

from sklearn.kernel_approximation import Nystroem
from sklearn.pipeline import make_pipeline
from sklearn.svm import LinearSVC

from marlguard.detector.models.params import positive_int, positive_real
from marlguard.detector.models.sklearn_base import FlatSklearn


class SVM(FlatSklearn):
    """RBF-kernel SVM, approximated: a Nystroem map of ``components`` landmarks, then a linear SVM. Learns
    the overridden/normal boundary from labelled windows; the score is the signed margin."""

    name = "svm"
    max_train = 60_000
    score_method = "decision_function"
    param_rules = {"components": positive_int(), "c": positive_real()}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, components: int = 300, c: float = 1.0):
        super().__init__(env, window, seed)
        self.components, self.c = components, c

    def _estimator(self):
        return make_pipeline(Nystroem(gamma=None, n_components=self.components, random_state=self.seed),
                             LinearSVC(C=self.c, random_state=self.seed))
