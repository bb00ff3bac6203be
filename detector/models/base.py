"""The detector protocol, its safe on-disk format, and the registry.

Every model scores windows (``x`` (R, W, D) raw float32, ``mask`` (R, W)): higher = more anomalous.
sklearn conventions: ``__init__`` stores parameters only, ``fit`` returns self, fitted state ends in ``_``.
``calibrate`` sets ``threshold_`` for a false-positive rate on clean validation windows (never test data);
``flag`` is ``score > threshold_``.

On disk a model is a folder: ``model.json`` (format, name, parameters, threshold), ``arrays.npz`` (read
with ``allow_pickle=False``) and, per family, ``estimator.skops`` (skops with an explicit allow-list) or
``weights.pt`` (a tensor state dict read with ``weights_only=True``). Nothing executable is ever loaded.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from typing import ClassVar

import numpy as np

from marlguard.streams.artifacts import atomic_path, write_json
from marlguard.streams.envspec import env_spec
from marlguard.streams.errors import ArtifactError

FORMAT = "marlguard-detector/1"
REGISTRY: dict[str, type[Detector]] = {}


class ModelLoadError(ArtifactError):
    """A saved model that cannot be used; the message names the folder and the problem."""


def register(cls: type[Detector]) -> type[Detector]:
    REGISTRY[cls.name] = cls
    return cls


class Detector:
    """Base class: subclasses implement ``_fit``, ``_score`` and the persistence of their fitted state."""

    name: ClassVar[str] = ""
    needs_labels: ClassVar[bool] = False  # supervised models need y (overridden) in fit

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0):
        self.env, self.window, self.seed = env, window, seed

    # -- the protocol ----------------------------------------------------------------------------------
    def fit(self, x: np.ndarray, mask: np.ndarray, y: np.ndarray | None = None,
            clean: np.ndarray | None = None) -> Detector:
        """Learns from windows. ``y``: overridden at t (supervised models); ``clean``: rows of clean
        episodes, the only ones models of normal behaviour learn from (default: every row)."""
        if self.needs_labels and (y is None or len(np.unique(y)) < 2):
            raise ValueError(f"{self.name} is supervised: fit needs labels with both classes")
        self.spec_ = env_spec(self.env)
        x, mask = np.asarray(x, np.float32), np.asarray(mask, np.float32)
        clean = np.ones(len(x), bool) if clean is None else np.asarray(clean, bool)
        self._fit(x, mask, None if y is None else np.asarray(y, bool), clean)
        return self

    def score(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(R,) float64 anomaly scores, higher = more anomalous."""
        self._check_fitted()
        return np.asarray(self._score(np.asarray(x, np.float32), np.asarray(mask, np.float32)), np.float64)

    def score_and_attribute(self, x: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(scores, the blamed agent per window or None): models that attribute do both in one pass."""
        return self.score(x, mask), None

    def calibrate(self, x_clean: np.ndarray, mask_clean: np.ndarray, fpr: float = 0.01) -> Detector:
        """threshold_ = the (1 - fpr) quantile of scores on clean validation windows."""
        self.threshold_ = float(np.quantile(self.score(x_clean, mask_clean), 1.0 - fpr, method="higher"))
        self.fpr_ = fpr
        return self

    def flag(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        if not hasattr(self, "threshold_"):
            raise ValueError(f"{self.name} has no threshold: calibrate it on clean validation data first")
        return self.score(x, mask) > self.threshold_

    def get_params(self) -> dict:
        names = [p for p in inspect.signature(type(self).__init__).parameters if p != "self"]
        return {n: getattr(self, n) for n in names}

    # -- for subclasses --------------------------------------------------------------------------------
    def _fit(self, x, mask, y, clean) -> None:
        raise NotImplementedError

    def _score(self, x, mask) -> np.ndarray:
        raise NotImplementedError

    def _arrays(self) -> dict[str, np.ndarray]:
        """Fitted numpy state to save (besides files a family writes itself)."""
        return {}

    def _restore(self, arrays: dict[str, np.ndarray], folder: Path) -> None:
        raise NotImplementedError

    def _save_files(self, folder: Path) -> None:
        """Family-specific files (skops estimator, torch weights)."""

    def _check_fitted(self) -> None:
        if not hasattr(self, "spec_"):
            raise ValueError(f"{self.name} is not fitted")

    # -- persistence -----------------------------------------------------------------------------------
    def save(self, folder) -> Path:
        self._check_fitted()
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        meta = {"format": FORMAT, "name": self.name, "params": self.get_params(),
                "threshold": getattr(self, "threshold_", None), "fpr": getattr(self, "fpr_", None)}
        write_json(folder / "model.json", meta, indent=1)  # each file whole or not at all
        with atomic_path(folder / "arrays.npz") as tmp:
            np.savez(tmp, **self._arrays())
        self._save_files(folder)
        return folder


def read_json(folder: Path, name: str, what: str) -> dict:
    """``folder/name`` parsed, or ModelLoadError naming the file."""
    path = folder / name
    if not path.is_file():
        raise ModelLoadError(f"{folder}: no {name} (not a saved marlguard {what})")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ModelLoadError(f"{path}: not readable JSON ({err})") from None


def load_model(folder) -> Detector:
    """A saved model, checked; ModelLoadError ``"<folder>: <problem>"`` otherwise."""
    folder = Path(folder)
    meta = read_json(folder, "model.json", "model")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelLoadError(f"{folder}: format {meta.get('format') if isinstance(meta, dict) else None!r}, expected {FORMAT!r}")
    cls = REGISTRY.get(meta.get("name"))
    if cls is None:
        raise ModelLoadError(f"{folder}: unknown model {meta.get('name')!r}; known: {', '.join(sorted(REGISTRY))}")
    try:
        model = cls(**meta["params"])
        model.spec_ = env_spec(model.env)
        with np.load(folder / "arrays.npz", allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        model._restore(arrays, folder)
    except ModelLoadError:
        raise
    except Exception as err:  # a corrupt or mismatched file of any kind: one line, named
        detail = " ".join(str(err).split())
        detail = detail if len(detail) <= 240 else detail[:240] + " ..."  # torch's refusals run to pages
        raise ModelLoadError(f"{folder}: cannot load {meta.get('name')} ({type(err).__name__}: {detail})") from None
    if meta.get("threshold") is not None:
        model.threshold_, model.fpr_ = float(meta["threshold"]), meta.get("fpr")
    return model
