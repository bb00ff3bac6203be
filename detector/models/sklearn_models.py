"""Random Forest, SVM and KNN over flattened, normalised windows (supervised: clean + attacked data).

Each learns p(overridden | window) from labelled windows of clean and attacked episodes. The forms are
chosen to keep up with a stream: a depth-capped forest of few trees; an RBF SVM approximated by a
Nystroem feature map under a linear SVM; KNN on a subsample after a PCA projection.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import skops.io as sio
from sklearn.decomposition import PCA
from sklearn.ensemble import RandomForestClassifier
from sklearn.kernel_approximation import Nystroem
from sklearn.neighbors import KNeighborsClassifier
from sklearn.pipeline import make_pipeline
from sklearn.svm import LinearSVC

from marlguard.detector.features import Normalizer
from marlguard.detector.models.base import Detector, ModelLoadError, register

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

    needs_labels = True
    max_train = 200_000

    def _estimator(self):
        raise NotImplementedError

    def _fit(self, x, mask, y, clean) -> None:
        self.norm_ = Normalizer().fit(x[mask > 0])
        rows = np.arange(len(x))
        if len(rows) > self.max_train:
            rows = np.sort(np.random.default_rng(self.seed).choice(rows, self.max_train, replace=False))
        self.estimator_ = self._estimator().fit(flatten(self.norm_, x[rows], mask[rows]), y[rows])

    def _score(self, x, mask) -> np.ndarray:
        feats = flatten(self.norm_, x, mask)
        if hasattr(self.estimator_, "predict_proba"):
            return self.estimator_.predict_proba(feats)[:, 1]
        return self.estimator_.decision_function(feats)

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


@register
class RandomForest(FlatSklearn):
    """Random Forest classifier of windows: learns which windows of clean and attacked episodes were
    overridden. ``trees`` depth-capped trees keep scoring cheap."""

    name = "random_forest"

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, trees: int = 40, depth: int = 14):
        super().__init__(env, window, seed)
        self.trees, self.depth = trees, depth

    def _estimator(self):
        return RandomForestClassifier(self.trees, max_depth=self.depth, min_samples_leaf=4, n_jobs=1,
                                      random_state=self.seed)


@register
class SVM(FlatSklearn):
    """RBF-kernel SVM, approximated: a Nystroem map of ``components`` landmarks, then a linear SVM. Learns
    the overridden/normal boundary from labelled windows; the score is the signed margin."""

    name = "svm"
    max_train = 60_000

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, components: int = 300, c: float = 1.0):
        super().__init__(env, window, seed)
        self.components, self.c = components, c

    def _estimator(self):
        return make_pipeline(Nystroem(gamma=None, n_components=self.components, random_state=self.seed),
                             LinearSVC(C=self.c, random_state=self.seed))


@register
class KNN(FlatSklearn):
    """k-nearest-neighbour vote over labelled windows, in a ``dims``-dimensional PCA projection of a
    ``max_train`` subsample (the projection and subsample keep queries fast enough for a stream)."""

    name = "knn"
    max_train = 20_000

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, k: int = 15, dims: int = 32):
        super().__init__(env, window, seed)
        self.k, self.dims = k, dims

    def _estimator(self):
        return make_pipeline(PCA(self.dims, random_state=self.seed), KNeighborsClassifier(self.k))
