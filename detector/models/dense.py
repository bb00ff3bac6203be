"""The paper's dense baseline: a 4-layer dense classifier of windows (supervised).

It learns p(overridden at t | window) from labelled windows of clean and attacked episodes (binary
cross-entropy on the override label) over the flattened window; the score is that probability's logit.
"""

from __future__ import annotations

from torch import nn

from marlguard.detector.models.torch_base import SupervisedNet


class _DenseNet(nn.Module):
    def __init__(self, n_in: int, hidden: int):
        super().__init__()
        layers, d = [], n_in
        for _ in range(3):
            layers += [nn.Linear(d, hidden), nn.ReLU()]
            d = hidden
        self.net = nn.Sequential(nn.Flatten(), *layers, nn.Linear(d, 1))  # 4 dense layers

    def forward(self, seq):
        return self.net(seq).squeeze(-1)


class Dense(SupervisedNet):
    """4-layer dense network over the flattened window (the paper's dense baseline)."""

    name = "dense"

    def _build(self):
        return _DenseNet(self.window * self.input_size, self.hidden)
