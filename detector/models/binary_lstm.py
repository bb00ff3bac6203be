"""The paper's binary LSTM: a 3-layer LSTM classifier of windows (supervised).

It learns p(overridden at t | window) from labelled windows of clean and attacked episodes (binary
cross-entropy on the override label), reading the window's steps in order and classifying the last one;
the score is that probability's logit.
"""

from __future__ import annotations

from torch import nn

from marlguard.detector.models.torch_base import SupervisedNet


class _LstmNet(nn.Module):
    def __init__(self, n_in: int, hidden: int, layers: int = 3):
        super().__init__()
        self.lstm = nn.LSTM(n_in, hidden, num_layers=layers, batch_first=True)
        self.head = nn.Linear(hidden, 1)

    def forward(self, seq):
        out, _ = self.lstm(seq)
        return self.head(out[:, -1]).squeeze(-1)


class BinaryLSTM(SupervisedNet):
    """3-layer LSTM over the window's steps, classifying the last step as overridden or normal."""

    name = "binary_lstm"

    def _build(self):
        return _LstmNet(self.input_size, self.hidden)
