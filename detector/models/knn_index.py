"""Exact k-nearest-neighbour votes, faster than scikit-learn's brute force on one thread: candidates from an
onnxruntime graph (float32 squared distances d32(z, p) = ||p||^2 - 2 z.p + ||z||^2 by one matrix product,
then TopK of the C = k + EXTRA smallest), re-ranked by exact float64 distances d(z, p) = ||z - p||^2.

The k nearest of the candidates are the k nearest of all points, as the reference finds them, when

    d_(k) + EPS32 n(z) < d32_(C)     (no point outside the candidates is nearer: float32's error is below
                                      EPS32 n(z), n(z) = ||z||^2 + max_p ||p||^2)
    d_(k+1) - d_(k) > EPS64 n(z)     (no tie the reference's own rounding could break either way)

and rows where either fails are scored by the reference. The vote is the share of class-1 labels among the
k nearest (uniform weights, as ``KNeighborsClassifier.predict_proba``'s column 1).
"""

from __future__ import annotations

import numpy as np

EXTRA = 16  # candidates beyond k
EPS32 = 1e-5  # relative bound on float32's distance error (float32's unit roundoff 6e-8 times a margin)
EPS64 = 1e-9  # ties closer than this (relative) go to the reference
BLOCK_ROWS = 64  # queries per onnxruntime call: one block's distances to 3,000 points stay in L2
CHECK_ROWS = 2048  # queries re-ranked at once


def _graph(points: np.ndarray, c: int) -> bytes:
    from onnx import TensorProto, helper, numpy_helper

    inits = [numpy_helper.from_array(np.ascontiguousarray(-2.0 * points.T, np.float32), "minus_2pt"),
             numpy_helper.from_array((points ** 2).sum(axis=1).astype(np.float32), "p2"),
             numpy_helper.from_array(np.array([c], np.int64), "c")]
    nodes = [helper.make_node("MatMul", ["z", "minus_2pt"], ["zp"]), helper.make_node("Add", ["zp", "p2"], ["d"]),
             helper.make_node("TopK", ["d", "c"], ["values", "indices"], largest=0, sorted=1)]
    d = points.shape[1]
    graph = helper.make_graph(nodes, "knn", [helper.make_tensor_value_info("z", TensorProto.FLOAT, ["rows", d])],
                              [helper.make_tensor_value_info("values", TensorProto.FLOAT, ["rows", c]),
                               helper.make_tensor_value_info("indices", TensorProto.INT64, ["rows", c])], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=9).SerializeToString()


class KnnIndex:
    """``vote(z)``: (share of class 1 among the k nearest, rows in doubt) over ``points`` labelled ``labels``."""

    def __init__(self, points: np.ndarray, labels: np.ndarray, k: int):
        from marlguard.detector.models.onnx_mlp import _session

        self.points, self.labels, self.k = np.asarray(points, np.float64), np.asarray(labels), k
        self.c = min(k + EXTRA, len(self.points))
        self.max_p2 = float((self.points ** 2).sum(axis=1).max())
        self._session = _session(_graph(self.points, self.c), 1)

    def __reduce__(self):
        return KnnIndex, (self.points, self.labels, self.k)

    def vote(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.asarray(z, np.float64)
        z32 = np.ascontiguousarray(z, np.float32)
        last, cand = np.empty(len(z), np.float32), np.empty((len(z), self.c), np.int64)
        for at in range(0, len(z), BLOCK_ROWS):
            values, cand[at:at + BLOCK_ROWS] = self._session.run(None, {"z": z32[at:at + BLOCK_ROWS]})
            last[at:at + BLOCK_ROWS] = values[:, -1]
        share, doubt = np.empty(len(z)), np.zeros(len(z), bool)
        for at in range(0, len(z), CHECK_ROWS):
            rows = slice(at, at + CHECK_ROWS)
            share[rows], doubt[rows] = self._block(z[rows], last[rows], cand[rows])
        return share, doubt

    def _block(self, z, last, cand) -> tuple[np.ndarray, np.ndarray]:
        z2 = (z ** 2).sum(axis=1)
        d = ((z[:, None, :] - self.points[cand]) ** 2).sum(axis=-1)
        order = np.argsort(d, axis=1, kind="stable")
        d, cand = np.take_along_axis(d, order, axis=1), np.take_along_axis(cand, order, axis=1)
        n = z2 + self.max_p2
        k = self.k
        complete = (self.c == len(self.points)) | (d[:, k - 1] + EPS32 * n < last + z2)
        untied = (d[:, k] - d[:, k - 1] > EPS64 * n) if self.c > k else np.ones(len(z), bool)
        return (self.labels[cand[:, :k]] == 1).mean(axis=1), ~(complete & untied)
