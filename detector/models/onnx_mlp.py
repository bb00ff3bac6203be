"""A ReLU MLP's forward pass on onnxruntime, built in memory from its weights (no file shipped, no new
weights): the inference form of a torch ``nn.Sequential`` of ``Linear`` and ``ReLU`` layers,

    h_0 = x,   h_k = relu(h_{k-1} W_k^T + b_k)  (k = 1 .. L-1),   logits = h_{L-1} W_L^T + b_L,

in float32 as torch computes it (the summation order differs: float32 rounding, not a different model).
Rows run through in blocks of ``block_rows`` so that one block's activations stay in the core's cache;
the session uses ``threads`` intra-op threads (one by default, as every marlguard process) and never
busy-waits. Copies and pickles carry the weights, and the session is rebuilt from them.

``precision="int8"`` (opt-in, never the default: an approximation of these weights, not their inference
form) is onnxruntime's dynamic quantisation of the hidden-to-hidden layers (k = 2 .. L-1, nearly all of the
work): W_k in int8 per output column (scale max_i |W_k[j, i]| / 127 for column j), h_{k-1} >= 0 in uint8
with the scale max(h_{k-1}) / 255 of each block, their products summed in int32 (AVX-512 VNNI) and scaled
back to float32; the first and last layers stay float32.
"""

from __future__ import annotations

import numpy as np

BLOCK_ROWS = 1024
"""Rows per onnxruntime call (the activations of 1024 rows x 256 units stay in a 1 MiB L2)."""
OPSET = 17
PRECISIONS = ("float32", "int8")


def _graph(weights: list[tuple[np.ndarray, np.ndarray]]) -> bytes:
    from onnx import TensorProto, helper, numpy_helper

    nodes, inits, cur = [], [], "x"
    for k, (w, b) in enumerate(weights):
        inits += [numpy_helper.from_array(np.ascontiguousarray(w.T, np.float32), f"w{k}"),
                  numpy_helper.from_array(np.asarray(b, np.float32), f"b{k}")]
        nodes += [helper.make_node("MatMul", [cur, f"w{k}"], [f"m{k}"], name=f"matmul{k}"),
                  helper.make_node("Add", [f"m{k}", f"b{k}"], [f"a{k}"])]
        cur = f"a{k}"
        if k < len(weights) - 1:
            nodes.append(helper.make_node("Relu", [cur], [f"r{k}"]))
            cur = f"r{k}"
    n_in, n_out = weights[0][0].shape[1], weights[-1][0].shape[0]
    graph = helper.make_graph(nodes, "mlp", [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["rows", n_in])],
                              [helper.make_tensor_value_info(cur, TensorProto.FLOAT, ["rows", n_out])], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], ir_version=9).SerializeToString()


def _int8(graph: bytes, layers: int) -> bytes:
    """The graph with onnxruntime's dynamic int8 quantisation (per-column weights) of its hidden-to-hidden
    MatMuls (k = 2 .. L-1: the first and last layers, a few per cent of the work, stay float32)."""
    import logging
    import tempfile
    from pathlib import Path

    from onnxruntime.quantization import QuantType, quantize_dynamic

    with tempfile.TemporaryDirectory(prefix="marlguard-int8-") as tmp:
        src, dst = Path(tmp) / "f32.onnx", Path(tmp) / "int8.onnx"
        src.write_bytes(graph)
        before = logging.root.manager.disable
        logging.disable(logging.WARNING)  # its advice to pre-process the graph (shapes: nothing to infer here)
        try:
            quantize_dynamic(src, dst, weight_type=QuantType.QInt8, per_channel=True,
                             nodes_to_quantize=[f"matmul{k}" for k in range(1, layers - 1)])
        finally:
            logging.disable(before)
        return dst.read_bytes()


def _session(graph: bytes, threads: int):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")  # no busy-wait beside others
    options.log_severity_level = 3
    return ort.InferenceSession(graph, options, providers=["CPUExecutionProvider"])


class OnnxMLP:
    """``logits(x)``: (R, n_in) float32 -> (R, n_out) float32, the MLP of the module docstring."""

    def __init__(self, weights: list[tuple[np.ndarray, np.ndarray]], threads: int = 1, block_rows: int = BLOCK_ROWS,
                 precision: str = "float32"):
        if precision not in PRECISIONS:
            raise ValueError(f"precision {precision!r}, expected one of {', '.join(PRECISIONS)}")
        self.weights = [(np.asarray(w, np.float32), np.asarray(b, np.float32)) for w, b in weights]
        self.threads, self.block_rows, self.precision = threads, block_rows, precision
        self.n_out = self.weights[-1][0].shape[0]
        graph = _graph(self.weights)
        self._session = _session(_int8(graph, len(self.weights)) if precision == "int8" else graph, threads)
        self._output = self._session.get_outputs()[0].name

    @classmethod
    def from_sequential(cls, net, threads: int = 1, precision: str = "float32") -> OnnxMLP:
        """From a torch ``nn.Sequential`` of Linear and ReLU layers (ReLU after every Linear but the last)."""
        import torch

        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        kinds = [type(m) for m in net]
        if kinds != [torch.nn.Linear, torch.nn.ReLU] * (len(linears) - 1) + [torch.nn.Linear]:
            raise ValueError("OnnxMLP takes Linear layers with a ReLU between each two")
        return cls([(m.weight.detach().numpy(), m.bias.detach().numpy()) for m in linears], threads,
                   precision=precision)

    def __reduce__(self):
        return OnnxMLP, (self.weights, self.threads, self.block_rows, self.precision)

    def logits(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, np.float32)
        out = np.empty((len(x), self.n_out), np.float32)
        for k in range(0, len(x), self.block_rows):
            out[k:k + self.block_rows] = self._session.run([self._output], {"x": x[k:k + self.block_rows]})[0]
        return out
