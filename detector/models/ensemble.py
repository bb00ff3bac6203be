"""The ensemble of the binary LSTM and the predictive LSTM (the paper's best model).

Each component's score is turned into its percentile among clean validation scores, and the ensemble's
score combines the two:  s = max(F_b(s_b), F_p(s_p))  ("max") or  s = (F_b(s_b) + F_p(s_p)) / 2  ("mean"),
F the empirical CDF on clean validation windows (refitted by ``calibrate``; until then on the clean
training windows). With ``rule="auto"`` the rule is chosen by :meth:`choose_rule` on held-out attacked
training episodes (AUROC within them), never on test data (training calls it as the model's
:meth:`post_fit_choice`); until then it is "max". Beyond the largest
reference score F keeps rising linearly, so very anomalous windows still rank above merely unusual ones.
The binary LSTM learns from labelled clean + attacked windows, the predictive LSTM from clean ones only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from marlguard.detector.models.base import Detector, ModelLoadError, load_model
from marlguard.detector.models.binary_lstm import BinaryLSTM
from marlguard.detector.models.params import OneOf, positive_int
from marlguard.detector.models.predictive_lstm import PredictiveLSTM

LEVELS = np.linspace(0.0, 1.0, 1001)
RULES = {"max": np.maximum, "mean": lambda a, b: (a + b) / 2}


def reference(scores: np.ndarray) -> np.ndarray:
    return np.quantile(scores, LEVELS)


def percentile(scores: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Empirical CDF by interpolation between reference quantiles; linear beyond the top one."""
    p = np.interp(scores, ref, LEVELS)
    spread = max(ref[-1] - ref[0], 1e-12)
    return np.where(scores > ref[-1], 1.0 + (scores - ref[-1]) / spread, p)


class Ensemble(Detector):
    name = "ensemble"
    supervised = True
    attributes_agent = True
    has_epochs = True
    has_hidden = True
    primary_rank = 1  # the paper's best model: a set's verdict when it holds one
    param_rules = {"hidden": positive_int(), "epochs": positive_int(), "rule": OneOf(("auto", *RULES))}

    # hidden 32: both components together cost ~7 us per window on one core (64 cost ~23 us), which is
    # what lets one live detector keep up with tens of thousands of steps per second
    def __init__(self, env: str = "spread", window: int = 4, seed: int = 0, hidden: int = 32, epochs: int = 4,
                 rule: str = "auto"):
        super().__init__(env, window, seed)
        self.hidden, self.epochs, self.rule = hidden, epochs, rule

    @classmethod
    def _test_params(cls) -> dict:
        return {"epochs": 12}  # more passes over the checks' small data

    def _parts(self):
        kw = dict(env=self.env, window=self.window, seed=self.seed, hidden=self.hidden, epochs=self.epochs)
        return BinaryLSTM(**kw), PredictiveLSTM(**kw)

    def _fit(self, x, mask, y, clean) -> None:
        binary, predictive = self._parts()
        self.binary_ = binary.fit(x, mask, y)
        self.predictive_ = predictive.fit(x, mask, clean=clean)
        self._reference(x[clean], mask[clean])
        self.rule_ = "max" if self.rule == "auto" else self.rule
        self.rule_auroc_ = np.full(len(RULES), np.nan)

    def choose_rule(self, x, mask, y) -> Ensemble:
        """With rule="auto": keeps the rule with the highest AUROC on these (held-out, attacked) windows."""
        from sklearn.metrics import roc_auc_score

        self._check_fitted()
        y = np.asarray(y, bool)
        if self.rule != "auto" or y.all() or not y.any():
            return self
        b, p = self.components(np.asarray(x, np.float32), np.asarray(mask, np.float32))
        self.rule_auroc_ = np.array([roc_auc_score(y, combine(b, p)) for combine in RULES.values()])
        self.rule_ = list(RULES)[int(np.argmax(self.rule_auroc_))]
        return self

    def post_fit_choice(self, x, mask, y) -> str | None:
        """The combination rule, chosen on held-out attacked training windows (:meth:`choose_rule`)."""
        self.choose_rule(x, mask, y)
        if self.rule != "auto":
            return None
        return (f"combines its parts by {self.rule_!r} (AUROC on {len(y)} held-out attacked windows: "
                f"{', '.join(f'{a:.4f}' for a in self.rule_auroc_)})")

    def _reference(self, x, mask) -> None:
        self.ref_binary_ = reference(self.binary_.score(x, mask))
        self.ref_predictive_ = reference(self.predictive_.score(x, mask))

    def components(self, x, mask) -> tuple[np.ndarray, np.ndarray]:
        """The two percentiles (binary, predictive) per window."""
        return (percentile(self.binary_.score(x, mask), self.ref_binary_),
                percentile(self.predictive_.score(x, mask), self.ref_predictive_))

    def _score(self, x, mask) -> np.ndarray:
        return RULES[self.rule_](*self.components(x, mask))

    def score_and_attribute(self, x, mask) -> tuple[np.ndarray, np.ndarray]:
        """The ensemble score and the predictive LSTM's blamed agent from one pass of each component."""
        self._check_fitted()
        surprise, blamed = self.predictive_.score_and_attribute(x, mask)
        binary = percentile(self.binary_.score(x, mask), self.ref_binary_)
        return RULES[self.rule_](binary, percentile(surprise, self.ref_predictive_)), blamed

    def calibrate(self, x_clean, mask_clean, fpr: float = 0.01) -> Ensemble:
        self._reference(np.asarray(x_clean, np.float32), np.asarray(mask_clean, np.float32))
        return super().calibrate(x_clean, mask_clean, fpr)

    def _arrays(self):
        return {"ref_binary": self.ref_binary_, "ref_predictive": self.ref_predictive_, "rule": np.array(self.rule_),
                "rule_auroc": self.rule_auroc_}

    def _save_files(self, folder: Path) -> None:
        self.binary_.save(folder / "binary")
        self.predictive_.save(folder / "predictive")

    def _restore(self, arrays, folder: Path) -> None:
        self.ref_binary_, self.ref_predictive_ = arrays["ref_binary"], arrays["ref_predictive"]
        self.rule_ = str(arrays["rule"]) if "rule" in arrays else "max"  # sets saved before the rule choice
        self.rule_auroc_ = arrays.get("rule_auroc", np.full(len(RULES), np.nan))
        if self.rule_ not in RULES:
            raise ModelLoadError(f"{folder}: ensemble rule {self.rule_!r} is not one of {', '.join(RULES)}")
        self.binary_, self.predictive_ = load_model(folder / "binary"), load_model(folder / "predictive")
