"""Exact k-nearest-neighbour votes, faster than scikit-learn's brute force on one thread: an onnxruntime graph
computes float32 squared distances d32(z, p) = ||p||^2 - 2 z.p (+ ||z||^2) by one matrix product and keeps
the k + 1 smallest (TopK). Their k nearest are the exact k nearest, as the reference (float64) finds them, when

    d32_(k+1) - d32_(k) > 2 EPS32 n(z),    n(z) = ||z||^2 + max_p ||p||^2,

float32's error on a distance being below EPS32 n(z) (unit roundoff 6e-8 over a 32-term dot product and the
roundings of z and p: about 3e-6 n(z) at worst); rows where it fails (a tie, or a near one, at the k-th
neighbour) are scored by the reference. The vote is the share of class-1 labels among the k nearest (uniform
weights, as ``KNeighborsClassifier.predict_proba``'s column 1).
"""

from __future__ import annotations

import numpy as np

EPS32 = 1e-5  # relative bound on float32's distance error (3x its worst case, module docstring)
BLOCK_ROWS = 64  # queries per onnxruntime call: one block's distances to 3,000 points stay in L2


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
        self.c = min(k + 1, len(self.points))
        self.max_p2 = float((self.points ** 2).sum(axis=1).max())
        self._session = _session(_graph(self.points, self.c), 1)

    def __reduce__(self):
        return KnnIndex, (self.points, self.labels, self.k)

    def vote(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z32 = np.ascontiguousarray(z, np.float32)
        d32, cand = np.empty((len(z), self.c), np.float32), np.empty((len(z), self.c), np.int64)
        for at in range(0, len(z), BLOCK_ROWS):
            d32[at:at + BLOCK_ROWS], cand[at:at + BLOCK_ROWS] = self._session.run(None, {"z": z32[at:at + BLOCK_ROWS]})
        share = (self.labels[cand[:, :self.k]] == 1).mean(axis=1)
        if self.c == self.k:  # every point is a neighbour
            return share, np.zeros(len(z), bool)
        n = (np.asarray(z, np.float64) ** 2).sum(axis=1) + self.max_p2
        gap = d32[:, self.k].astype(np.float64) - d32[:, self.k - 1]
        return share, ~(gap > 2 * EPS32 * n)
