"""Shared machinery of the torch detectors: normalised inputs, a seeded training loop, safe weights.

Inputs are the normalised window (padding zero) with the mask as an extra channel: (R, W, D + 1).
Training: Adam, minibatches drawn by a seeded generator, one torch thread; ``epochs`` passes.
Weights are saved as a tensor state dict and read back with ``torch.load(weights_only=True)``.
:class:`SupervisedNet` is the supervised form (dense, binary LSTM): p(overridden at t | window) learnt with
binary cross-entropy on the override label from labelled clean and attacked windows; its score is that
probability's logit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from marlguard.detector.features import Normalizer, feature_size
from marlguard.detector.models.base import Detector, ModelLoadError
from marlguard.detector.models.params import positive_int, positive_real


def as_sequence(norm: Normalizer, x: np.ndarray, mask: np.ndarray) -> torch.Tensor:
    z = norm.transform(x, mask)
    return torch.from_numpy(np.concatenate([z, mask[..., None]], axis=-1).astype(np.float32))


class TorchDetector(Detector):
    """Subclasses build ``self.net_`` in ``_build`` and define ``_loss`` and ``_forward_score``."""

    has_epochs = True
    has_hidden = True
    param_rules = {"hidden": positive_int(), "epochs": positive_int(), "batch": positive_int(), "lr": positive_real()}
    score_batch = 1024  # windows per forward pass: a block whose activations stay in cache (the LSTMs score
    # 2-3x faster than at 8192, with the same scores; tools/lab/bench/scoring.py)

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, hidden: int = 64, epochs: int = 4,
                 batch: int = 256, lr: float = 2e-3):
        super().__init__(env, window, seed)
        self.hidden, self.epochs, self.batch, self.lr = hidden, epochs, batch, lr

    @classmethod
    def _test_params(cls) -> dict:
        return {"epochs": 12}  # more passes over the checks' small data

    @property
    def input_size(self) -> int:
        return feature_size(self.spec_) + 1

    def _build(self) -> nn.Module:
        raise NotImplementedError

    def _loss(self, out, target) -> torch.Tensor:
        raise NotImplementedError

    def _forward_score(self, seq: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _train(self, seq: torch.Tensor, target: torch.Tensor) -> None:
        torch.manual_seed(self.seed)
        self.net_ = self._build()
        opt = torch.optim.Adam(self.net_.parameters(), lr=self.lr)
        rng = np.random.default_rng(self.seed)
        self.net_.train()
        for _ in range(self.epochs):
            for rows in np.array_split(rng.permutation(len(seq)), max(1, len(seq) // self.batch)):
                idx = torch.from_numpy(rows)
                loss = self._loss(self.net_(seq[idx]), target[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
        self.net_.eval()

    @torch.no_grad()
    def _score(self, x, mask) -> np.ndarray:
        seq = as_sequence(self.norm_, x, mask)
        parts = [self._forward_score(seq[k:k + self.score_batch]) for k in range(0, len(seq), self.score_batch)]
        return torch.cat(parts).double().numpy() if parts else np.zeros(0)

    def _arrays(self) -> dict[str, np.ndarray]:
        return self.norm_.state()

    def _save_files(self, folder: Path) -> None:
        torch.save(self.net_.state_dict(), folder / "weights.pt")

    def _restore(self, arrays, folder: Path) -> None:
        self.norm_ = Normalizer.from_state(arrays)
        self.net_ = self._build()
        state = torch.load(folder / "weights.pt", map_location="cpu", weights_only=True)
        want = self.net_.state_dict()
        if set(state) != set(want) or any(state[k].shape != want[k].shape for k in want):
            missing = sorted(set(want) - set(state)) or sorted(k for k in want if k in state and state[k].shape != want[k].shape)
            raise ModelLoadError(f"{folder / 'weights.pt'}: weights do not fit this version's {self.name} "
                                 f"(hidden {self.hidden}; e.g. {missing[:1] or sorted(set(state) - set(want))[:1]} "
                                 "differs): refit the model set with this version")
        self.net_.load_state_dict(state)
        self.net_.eval()


class SupervisedNet(TorchDetector):
    """A network of p(overridden at t | window); subclasses build it in ``_build``."""

    supervised = True

    def _fit(self, x, mask, y, clean) -> None:
        self.norm_ = Normalizer().fit(x[mask > 0])
        target = torch.from_numpy(np.asarray(y, np.float32))
        self._train(as_sequence(self.norm_, x, mask), target)

    def _loss(self, out, target):
        return nn.functional.binary_cross_entropy_with_logits(out, target)

    def _forward_score(self, seq):
        return self.net_(seq)
