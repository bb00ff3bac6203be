"""Shared machinery of the scikit-learn detectors (random forest, SVM, KNN, the action-only baseline):
an estimator over flattened, normalised windows, learnt from labelled clean and attacked windows
(supervised), saved with skops under an allow-list of sklearn's own types.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np
import skops.io as sio

from marlguard.detector.features import Normalizer
from marlguard.detector.models.base import Detector, ModelLoadError

# Types skops may rebuild: sklearn's own, nothing else (an allow-list, never "whatever the file asks").
TRUSTED = [
    "sklearn.tree._tree.Tree", "sklearn.ensemble._forest.RandomForestClassifier",
    "sklearn.tree._classes.DecisionTreeClassifier", "sklearn.pipeline.Pipeline",
    "sklearn.kernel_approximation.Nystroem", "sklearn.svm._classes.LinearSVC", "sklearn.decomposition._pca.PCA",
    "sklearn.neighbors._classification.KNeighborsClassifier", "sklearn.neighbors._kd_tree.KDTree",
    "sklearn.neighbors._ball_tree.BallTree", "numpy.dtype", "numpy.ndarray", "builtins.slice",
]


def flatten(norm: Normalizer, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(R, W*D + W) float64: normalised window rows (padding zero) followed by the mask.

    float64, because sklearn's float32 kernels round differently with the batch size, and a window must
    score the same alone as in a batch.
    """
    z = norm.transform(x, mask)
    return np.concatenate([z.reshape(len(z), -1), mask], axis=1).astype(np.float64)


class FlatSklearn(Detector):
    """Shared machinery: normaliser on real (unmasked) rows, estimator on flattened windows."""

    supervised = True
    max_train = 200_000  # rows the estimator learns from at most (a seeded subsample beyond)
    score_method: ClassVar[str] = "predict_proba"  # the estimator's method giving the score (column 1 if 2-D)

    def _estimator(self):
        raise NotImplementedError

    def _fit(self, x, mask, y, clean) -> None:
        self.norm_ = Normalizer().fit(x[mask > 0])
        rows = np.arange(len(x))
        if len(rows) > self.max_train:
            rows = np.sort(np.random.default_rng(self.seed).choice(rows, self.max_train, replace=False))
        self.estimator_ = self._estimator().fit(flatten(self.norm_, x[rows], mask[rows]), y[rows])

    def _score(self, x, mask) -> np.ndarray:
        out = getattr(self.estimator_, self.score_method)(flatten(self.norm_, x, mask))
        return out[:, 1] if out.ndim == 2 else out

    def _arrays(self) -> dict[str, np.ndarray]:
        return self.norm_.state()

    def _save_files(self, folder: Path) -> None:
        (folder / "estimator.skops").write_bytes(sio.dumps(self.estimator_))

    def _restore(self, arrays, folder: Path) -> None:
        self.norm_ = Normalizer.from_state(arrays)
        path = folder / "estimator.skops"
        untrusted = set(sio.get_untrusted_types(file=path)) - set(TRUSTED)
        if untrusted:
            raise ModelLoadError(f"{path}: refuses to load types outside the allow-list: {', '.join(sorted(untrusted))}")
        self.estimator_ = sio.load(path, trusted=TRUSTED)
