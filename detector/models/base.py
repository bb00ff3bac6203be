"""The detector protocol, its safe on-disk format, and the registry.

Every model scores windows (``x`` (R, W, D) raw float32, ``mask`` (R, W)): higher = more anomalous.
It is a scikit-learn estimator: ``__init__`` stores its parameters unchanged (so ``sklearn.base.clone`` and
``get_params``/``set_params`` work), ``fit`` validates them first and returns self, fitted state ends in
``_``, and using a model before ``fit`` raises :class:`NotFittedError` (sklearn's). ``calibrate`` sets
``threshold_`` for a false-positive rate on clean validation windows (never test data); ``flag`` is
``score > threshold_``.

What a model can do is declared by capability flags on its class (``supervised``, ``attributes_agent``, ``per_agent_scores``,
``learns_online``, ``has_epochs``, ``has_hidden``, ``needs_policy``, ``primary_rank``, ``sequential_rank``), read by
training, model sets and the conformance checks
(:mod:`marlguard.detector.models.checks`) instead of lists of names.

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
from sklearn.base import BaseEstimator
from sklearn.exceptions import NotFittedError as SklearnNotFittedError

from marlguard.detector.models.params import Interval, OneOf, Rule
from marlguard.detector.models.registry import REGISTRY, register
from marlguard.streams.artifacts import atomic_path, write_json
from marlguard.streams.envspec import ENVS, env_spec
from marlguard.streams.errors import ArtifactError, UsageError

FORMAT = "marlguard-detector/1"

__all__ = ["FORMAT", "REGISTRY", "Detector", "ModelLoadError", "NotFittedError", "load_model", "read_json",
           "register"]


class ModelLoadError(ArtifactError):
    """A saved model that cannot be used; the message names the folder and the problem."""


class NotFittedError(SklearnNotFittedError, UsageError):
    """A detector used before ``fit`` (or flagging before ``calibrate``): sklearn's NotFittedError, and a
    marlguard usage error."""


class Detector(BaseEstimator):
    """Base class: subclasses implement ``_fit``, ``_score`` and the persistence of their fitted state."""

    name: ClassVar[str] = ""
    # -- capability flags (defaults: a frozen, unsupervised model of one score per window) ---------------
    supervised: ClassVar[bool] = False  # fit needs y (overridden at t) with both classes: attacked data
    attributes_agent: ClassVar[bool] = False  # score_and_attribute names a blamed good agent per window (or NO_AGENT)
    # agent_scores(x, mask) gives (R, monitored) per-agent scores c_i whose max over i is the score and whose
    # argmax is the blamed agent (score_agents); ``monitored_`` names the columns' environment agents
    per_agent_scores: ClassVar[bool] = False
    learns_online: ClassVar[bool] = False  # learn_normal keeps learning from windows judged normal
    has_epochs: ClassVar[bool] = False  # takes ``epochs``, the training budget FitConfig.epochs sets
    has_hidden: ClassVar[bool] = False  # takes ``hidden``, the width FitConfig.hidden sets
    needs_policy: ClassVar[bool] = False  # takes ``policy``, an exported team policy (FILE.onnx) its maker names
    # a model set's default primary (whose flag is the verdict) and the model its episode-level detector
    # runs over: the model of highest rank in the set, the first among equals
    primary_rank: ClassVar[int] = 0
    sequential_rank: ClassVar[int] = 0
    # -- parameter rules of this class's own parameters (merged along the class hierarchy) -------------
    param_rules: ClassVar[dict[str, Rule]] = {"env": OneOf(tuple(ENVS)), "window": Interval(int, 1),
                                              "seed": Interval(int, 0)}
    # checks of checks.check_detector this model is not expected to pass, and why (sklearn's _xfail_checks)
    _xfail_checks: ClassVar[dict[str, str]] = {}

    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0):
        self.env, self.window, self.seed = env, window, seed

    @classmethod
    def _test_params(cls) -> dict:
        """Parameters that make the conformance checks quick and still meaningful on their small data."""
        return {}

    # -- the protocol ----------------------------------------------------------------------------------
    def fit(self, x: np.ndarray, mask: np.ndarray, y: np.ndarray | None = None,
            clean: np.ndarray | None = None) -> Detector:
        """Learns from windows. ``y``: overridden at t (supervised models); ``clean``: rows of clean
        episodes, the only ones models of normal behaviour learn from (default: every row)."""
        self._validate_params()
        if self.supervised and (y is None or len(np.unique(y)) < 2):
            raise UsageError(f"{self.name} is supervised: fit needs labels with both classes")
        self.spec_ = env_spec(self.env)
        x, mask = np.asarray(x, np.float32), np.asarray(mask, np.float32)
        clean = np.ones(len(x), bool) if clean is None else np.asarray(clean, bool)
        self._fit(x, mask, None if y is None else np.asarray(y, bool), clean)
        return self

    def score(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(R,) float64 anomaly scores, higher = more anomalous."""
        self._check_fitted()
        if len(x) == 0:  # an empty batch (e.g. a micro-batch with nothing to score): families need not handle it
            return np.zeros(0)
        return np.asarray(self._score(np.asarray(x, np.float32), np.asarray(mask, np.float32)), np.float64)

    def score_and_attribute(self, x: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(scores, the blamed agent per window or None): models that attribute do both in one pass."""
        return self.score(x, mask), None

    def score_agents(self, x: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(scores, blamed agents, (R, monitored) per-agent scores) of a ``per_agent_scores`` model in one pass:
        score_t = max_i c_i,t, blamed_t = argmax_i c_i,t (nobody on a tie: blame.py)."""
        from marlguard.detector.models.blame import blame

        if not self.per_agent_scores:
            raise UsageError(f"{self.name} has no per-agent scores")
        self._check_fitted()
        if len(x) == 0:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros((0, len(self.monitored_)))
        c = np.asarray(self.agent_scores(np.asarray(x, np.float32), np.asarray(mask, np.float32)), np.float64)
        return c.max(axis=1), blame(c, self.monitored_), c

    def post_fit_choice(self, x: np.ndarray, mask: np.ndarray, y: np.ndarray) -> str | None:
        """A choice made after fit on held-out attacked training windows (never test data); what was
        chosen, in words, or None when the model has nothing to choose (the default)."""
        self._check_fitted()
        return None

    def learn_normal(self, x: np.ndarray) -> None:
        """Learns windows judged normal, in the order given (``learns_online`` models); a frozen model
        learns nothing after fit."""
        self._check_fitted()

    def set_online_rate(self, lr: float) -> bool:
        """Sets the step size ``learn_normal`` learns with, where the model has one (True); a model without
        one (the default) keeps learning as it does and returns False."""
        self._check_fitted()
        return False

    def calibrate(self, x_clean: np.ndarray, mask_clean: np.ndarray, fpr: float = 0.01) -> Detector:
        """threshold_ = the (1 - fpr) quantile of scores on clean validation windows."""
        self.threshold_ = float(np.quantile(self.score(x_clean, mask_clean), 1.0 - fpr, method="higher"))
        self.fpr_ = fpr
        return self

    @property
    def steps_read(self) -> int:
        """How many of a window's last steps ``score`` reads: windows of only those (x[:, -steps_read:]) give
        the same scores. The whole window unless a model says otherwise."""
        return self.window

    @property
    def calibrated(self) -> bool:
        return hasattr(self, "threshold_")

    def flag(self, x: np.ndarray, mask: np.ndarray) -> np.ndarray:
        if not self.calibrated:
            raise NotFittedError(f"{self.name} has no threshold: calibrate it on clean validation data first")
        return self.score(x, mask) > self.threshold_

    # -- parameters ------------------------------------------------------------------------------------
    @classmethod
    def rules(cls) -> dict[str, Rule]:
        """Every parameter's rule: each class's ``param_rules``, subclasses' overriding their bases'."""
        merged: dict[str, Rule] = {}
        for klass in reversed(cls.__mro__):
            merged.update(vars(klass).get("param_rules", {}))
        return merged

    def _validate_params(self) -> None:
        """UsageError naming the first parameter that breaks its rule."""
        rules = self.rules()
        for name, value in self.get_params(deep=False).items():
            problem = rules[name].problem(value) if name in rules else None
            if problem:
                raise UsageError(f"{self.name}: parameter {name}={value!r} {problem}")
        self._check_params()

    def _check_params(self) -> None:
        """Rules between parameters (raise UsageError naming them); none by default."""

    def _ordered_params(self) -> dict:
        """Parameters in the order of ``__init__``'s signature (sklearn's get_params sorts them)."""
        params = self.get_params(deep=False)
        return {n: params[n] for n in inspect.signature(type(self).__init__).parameters if n in params}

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

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "spec_")

    def _check_fitted(self) -> None:
        if not self.__sklearn_is_fitted__():
            raise NotFittedError(f"{self.name} is not fitted: call fit first (or load a saved model)")

    # -- persistence -----------------------------------------------------------------------------------
    def save(self, folder) -> Path:
        self._check_fitted()
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        meta = {"format": FORMAT, "name": self.name, "params": self._ordered_params(),
                "threshold": self.threshold_ if self.calibrated else None,
                "fpr": self.fpr_ if self.calibrated else None}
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


def _model_class(folder: Path, meta) -> type[Detector]:
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelLoadError(f"{folder}: format {meta.get('format') if isinstance(meta, dict) else None!r}, expected {FORMAT!r}")
    name = meta.get("name")
    if not isinstance(name, str) or name not in REGISTRY:
        raise ModelLoadError(f"{folder}: unknown model {name!r}; known: {', '.join(sorted(REGISTRY))}")
    return REGISTRY[name]


def load_model(folder) -> Detector:
    """A saved model, checked; ModelLoadError ``"<folder>: <problem>"`` otherwise."""
    folder = Path(folder)
    meta = read_json(folder, "model.json", "model")
    cls = _model_class(folder, meta)
    try:
        model = cls(**meta["params"])
        model._validate_params()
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
