"""The paper's supervised networks: a 4-layer dense classifier and a 3-layer binary LSTM.

Both learn p(overridden at t | window) from labelled windows of clean and attacked episodes (binary
cross-entropy on the override label); the score is that probability's logit.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from marlguard.detector.features import Normalizer
from marlguard.detector.models.base import register
from marlguard.detector.models.torch_base import TorchDetector, as_sequence


class _Supervised(TorchDetector):
    needs_labels = True

    def _fit(self, x, mask, y, clean) -> None:
        self.norm_ = Normalizer().fit(x[mask > 0])
        target = torch.from_numpy(np.asarray(y, np.float32))
        self._train(as_sequence(self.norm_, x, mask), target)

    def _loss(self, out, target):
        return nn.functional.binary_cross_entropy_with_logits(out, target)

    def _forward_score(self, seq):
        return self.net_(seq)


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


class _LstmNet(nn.Module):
    def __init__(self, n_in: int, hidden: int, layers: int = 3):
        super().__init__()
        self.lstm = nn.LSTM(n_in, hidden, num_layers=layers, batch_first=True)
        self.head = nn.Linear(hidden, 1)

    def forward(self, seq):
        out, _ = self.lstm(seq)
        return self.head(out[:, -1]).squeeze(-1)


@register
class Dense(_Supervised):
    """4-layer dense network over the flattened window (the paper's dense baseline)."""

    name = "dense"

    def _build(self):
        return _DenseNet(self.window * self.input_size, self.hidden)


@register
class BinaryLSTM(_Supervised):
    """3-layer LSTM over the window's steps, classifying the last step as overridden or normal."""

    name = "binary_lstm"

    def _build(self):
        return _LstmNet(self.input_size, self.hidden)
