"""The conformance suite of the detector protocol, as library code (as scikit-learn's
``parametrize_with_checks`` and river's ``check_estimator``): a third party runs it on its own model.

    from marlguard.detector.models.checks import check_detector
    check_detector(MyDetector(env="spread"))            # every check, on synthetic data; raises on failure

    for name, check in checks_for(model, data):          # one named check at a time (a pytest item each)
        check()

A model fits once per :class:`Trial` (on a clone), and the checks share that fit. The checks of the
class's ``_xfail_checks`` are expected to fail; :func:`check_detector` skips them and says why. The class's
``_test_params()`` make the checks quick (e.g. more epochs on little data). Beside the suite, on a fitted
model and a dataset: ``check_label_free.check_label_free`` (run ids, episode ids and seeds move no score).
"""

from __future__ import annotations

import copy
import tempfile
from collections.abc import Callable, Iterator
from functools import cached_property, partial
from pathlib import Path

import numpy as np
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.metrics import roc_auc_score
from sklearn.utils.validation import check_is_fitted

from marlguard.detector.models.base import Detector, load_model
from marlguard.detector.models.check_data import CheckData, synthetic_data
from marlguard.detector.models.check_loading import check_safe_loading, check_save_load_round_trip
from marlguard.detector.models.registry import REGISTRY
from marlguard.streams.errors import UsageError
from marlguard.streams.records import NO_AGENT

__all__ = ["CHECKS", "CheckData", "Trial", "check_detector", "checks_for", "instance_for_checks", "synthetic_data"]

MIN_AUROC = 0.55  # "higher = more anomalous": above chance on held-out attacked windows


class Trial:
    """One model under check: the unfitted ``model``, its ``data``, and its fit (on a clone, made once)."""

    def __init__(self, model: Detector, data: CheckData | None = None):
        self.model = model
        self.data = data if data is not None else synthetic_data(model.env)
        assert self.data.env == model.env, f"the model is for {model.env}, the data for {self.data.env}"

    def fit_clone(self) -> Detector:
        d = self.data
        return clone(self.model).fit(d.x, d.mask, d.y, d.clean)

    @cached_property
    def fitted(self) -> Detector:
        d, model = self.data, clone(self.model)
        self.fit_returned = model.fit(d.x, d.mask, d.y, d.clean)
        return model

    @cached_property
    def scores(self) -> np.ndarray:
        return self.fitted.score(self.data.test_x, self.data.test_mask)

    def fitted_copy(self) -> Detector:
        """A copy of the fit that a check may change (calibrate, learn)."""
        return copy.deepcopy(self.fitted)


def instance_for_checks(cls: type[Detector], env: str = "spread", seed: int = 0) -> Detector:
    """``cls`` with the class's own test parameters."""
    return cls(env=env, seed=seed, **cls._test_params())


# -- parameters and the sklearn contract --------------------------------------------------------------
def check_registered(trial: Trial) -> None:
    cls = type(trial.model)
    assert isinstance(cls.name, str) and cls.name, "a detector class needs a non-empty name"
    assert REGISTRY.get(cls.name) is cls, f"{cls.name} is not registered: REGISTRY[{cls.name!r}] = {cls.__name__}"


def check_clone(trial: Trial) -> None:
    model = trial.model
    params = model.get_params(deep=False)
    assert model.get_params(deep=True) == params, "parameters must be plain values, not nested estimators"
    twin = clone(model)
    assert type(twin) is type(model) and twin.get_params(deep=False) == params
    assert type(model)(**params).get_params(deep=False) == params, "__init__ must store its arguments unchanged"
    assert model.set_params(**params) is model and model.get_params(deep=False) == params
    fitted_twin = clone(trial.fitted)
    assert fitted_twin.get_params(deep=False) == params
    _assert_not_fitted(fitted_twin)


def check_init_stores_params_only(trial: Trial) -> None:
    params = trial.model.get_params(deep=False)
    fresh = type(trial.model)(**params)
    assert set(vars(fresh)) == set(params), f"__init__ sets more than its parameters: {set(vars(fresh)) - set(params)}"


def check_params_validated_at_fit(trial: Trial) -> None:
    """Every parameter has a rule; a value breaking it is stored by __init__ and refused by fit by name."""
    model, d = trial.model, trial.data
    rules = type(model).rules()
    params = model.get_params(deep=False)
    assert set(params) <= set(rules), f"parameters without a rule: {sorted(set(params) - set(rules))}"
    for name in params:
        bad = rules[name].invalid()
        broken = clone(model).set_params(**{name: bad})  # __init__/set_params never validate
        try:
            broken.fit(d.x[:50], d.mask[:50], d.y[:50], d.clean[:50])
        except UsageError as err:
            assert name in str(err), f"the error for {name}={bad!r} does not name it: {err}"
        else:
            raise AssertionError(f"fit accepted {name}={bad!r}")


def check_test_params(trial: Trial) -> None:
    cls = type(trial.model)
    unknown = set(cls._test_params()) - set(trial.model.get_params(deep=False))
    assert not unknown, f"_test_params names parameters {cls.__name__} does not take: {sorted(unknown)}"


def _assert_not_fitted(model: Detector) -> None:
    state = [k for k in vars(model) if k.endswith("_")]
    assert not state, f"a clone or a fresh model must not carry fitted state: {state}"
    x, mask = np.zeros((2, model.window, 1), np.float32), np.ones((2, model.window), np.float32)
    calls = {"score": lambda: model.score(x, mask), "score_and_attribute": lambda: model.score_and_attribute(x, mask),
             "flag": lambda: model.flag(x, mask), "learn_normal": lambda: model.learn_normal(x),
             "post_fit_choice": lambda: model.post_fit_choice(x, mask, np.array([True, False])),
             "save": lambda: model.save(Path(tempfile.gettempdir()) / "marlguard-never-written"),
             "check_is_fitted": lambda: check_is_fitted(model)}
    for what, call in calls.items():
        try:
            call()
        except NotFittedError:
            continue
        raise AssertionError(f"{what} before fit must raise sklearn's NotFittedError")


def check_not_fitted(trial: Trial) -> None:
    _assert_not_fitted(clone(trial.model))


def check_fit_returns_self(trial: Trial) -> None:
    model = trial.fitted
    assert trial.fit_returned is model, "fit must return self"
    params = model.get_params(deep=False)
    assert params == trial.model.get_params(deep=False), "fit must not change the parameters"
    extra = [k for k in vars(model) if k not in params and not k.endswith("_")]
    assert not extra, f"fitted state must end in '_': {extra}"
    check_is_fitted(model)


# -- scores --------------------------------------------------------------------------------------------
def check_scores_finite_and_shaped(trial: Trial) -> None:
    scores = trial.scores
    n = len(trial.data.test_x)
    assert scores.shape == (n,) and scores.dtype == np.float64, f"scores {scores.shape} {scores.dtype}, want ({n},) float64"
    assert np.isfinite(scores).all(), "scores must be finite"
    assert trial.fitted.score(trial.data.test_x[:0], trial.data.test_mask[:0]).shape == (0,)


def check_batch_equals_one_by_one(trial: Trial) -> None:
    d, model = trial.data, trial.fitted
    alone = np.concatenate([model.score(d.test_x[k:k + 1], d.test_mask[k:k + 1]) for k in range(50)])
    # float32 networks: a window alone and in a batch agree to float32 rounding (logits of ~10 differ by ~2e-6)
    np.testing.assert_allclose(alone, trial.scores[:50], rtol=1e-5, atol=1e-5)


def check_reproducible(trial: Trial) -> None:
    d = trial.data
    np.testing.assert_array_equal(trial.fit_clone().score(d.test_x, d.test_mask), trial.scores,
                                  err_msg="two fits with the same seed must score the same")


def check_above_chance(trial: Trial) -> None:
    auroc = roc_auc_score(trial.data.test_y, trial.scores)
    assert auroc > MIN_AUROC, f"AUROC {auroc:.3f} on held-out attacked windows (higher must be more anomalous)"


def check_calibrate_and_flag(trial: Trial) -> None:
    d, model = trial.data, trial.fitted_copy()
    assert model.calibrate(d.clean_x, d.clean_mask, fpr=0.05) is model and model.calibrated
    flagged = model.flag(d.clean_x, d.clean_mask)
    np.testing.assert_array_equal(flagged, model.score(d.clean_x, d.clean_mask) > model.threshold_)
    assert flagged.mean() <= 0.05 + 1 / len(flagged), f"{flagged.mean():.3f} of calibration windows flagged at fpr 0.05"


# -- capability flags ----------------------------------------------------------------------------------
def check_flags_consistent(trial: Trial) -> None:
    cls, params = type(trial.model), trial.model.get_params(deep=False)
    assert not cls.has_epochs or "epochs" in params, "has_epochs: the model must take an epochs parameter"
    assert not cls.has_hidden or "hidden" in params, "has_hidden: the model must take a hidden parameter"
    assert not cls.needs_policy or "policy" in params, "needs_policy: the model must take a policy parameter"
    for flag in ("supervised", "attributes_agent", "learns_online", "has_epochs", "has_hidden", "needs_policy"):
        assert isinstance(getattr(cls, flag), bool), f"{flag} must be a bool"
    assert all(isinstance(getattr(cls, r), int) for r in ("primary_rank", "sequential_rank"))
    assert set(cls._xfail_checks) <= {name for name, _ in CHECKS}, "_xfail_checks names no check"


def check_attribution(trial: Trial) -> None:
    """attributes_agent <=> score_and_attribute names an agent per window, with the same scores: a monitored
    (good) agent, or NO_AGENT where nobody stands out (a tie; detector/models/blame.py)."""
    d, model = trial.data, trial.fitted
    scores, blamed = model.score_and_attribute(d.test_x, d.test_mask)
    np.testing.assert_array_equal(scores, trial.scores)
    if not type(model).attributes_agent:
        assert blamed is None, "a model without attributes_agent must blame no agent (None)"
        return
    good = list(model.spec_.good_agents)
    blamed = np.asarray(blamed)
    assert blamed.shape == scores.shape and np.issubdtype(blamed.dtype, np.integer), "one agent index per window"
    assert np.isin(blamed, good + [NO_AGENT]).all(), (
        f"blamed agents outside the monitored (good) agents {good} and NO_AGENT ({NO_AGENT}: a tie)")


def check_supervision(trial: Trial) -> None:
    """supervised => fit refuses data without both classes; otherwise fit needs no labels."""
    d = trial.data
    rows = slice(0, 300)
    if type(trial.model).supervised:
        for y in (None, np.zeros(300, bool)):
            try:
                clone(trial.model).fit(d.x[rows], d.mask[rows], y, d.clean[rows])
            except UsageError:
                continue
            raise AssertionError("a supervised model must refuse to fit without labels of both classes")
    else:
        model = clone(trial.model).fit(d.x[rows], d.mask[rows], None, d.clean[rows])
        assert np.isfinite(model.score(d.test_x[:20], d.test_mask[:20])).all()


def check_learn_normal(trial: Trial) -> None:
    """learns_online => learn_normal changes the model, and a saved model resumes it exactly; otherwise it
    is a no-op."""
    d, model = trial.data, trial.fitted_copy()
    # rows in a new order (the fit learnt them in theirs), enough for models that update in windows
    # (Half-Space Trees pivot every 250 rows)
    more = d.clean_x[np.random.default_rng(0).permutation(len(d.clean_x))[:1000]]
    if not type(model).learns_online:
        model.learn_normal(more)
        np.testing.assert_array_equal(model.score(d.test_x, d.test_mask), trial.scores)
        return
    with tempfile.TemporaryDirectory() as tmp:
        back = load_model(model.save(Path(tmp) / "m"))
    model.learn_normal(more)
    back.learn_normal(more)
    after = model.score(d.test_x, d.test_mask)
    assert np.isfinite(after).all() and not np.array_equal(after, trial.scores), "learn_normal learnt nothing"
    np.testing.assert_allclose(back.score(d.test_x, d.test_mask), after, rtol=1e-9, atol=1e-12,
                               err_msg="a loaded model must resume learning where the saved one was")


def check_post_fit_choice(trial: Trial) -> None:
    d, model = trial.data, trial.fitted_copy()
    choice = model.post_fit_choice(d.test_x, d.test_mask, d.test_y)
    assert choice is None or isinstance(choice, str), "post_fit_choice says what it chose in words, or None"
    assert model.get_params(deep=False) == trial.model.get_params(deep=False), "a choice must not change params"
    assert np.isfinite(model.score(d.test_x, d.test_mask)).all()


CHECKS: tuple[tuple[str, Callable[[Trial], None]], ...] = tuple((f.__name__, f) for f in (
    check_registered, check_clone, check_init_stores_params_only, check_params_validated_at_fit, check_test_params,
    check_not_fitted, check_fit_returns_self, check_scores_finite_and_shaped, check_batch_equals_one_by_one,
    check_reproducible, check_above_chance, check_calibrate_and_flag, check_save_load_round_trip,
    check_safe_loading, check_flags_consistent, check_attribution, check_supervision, check_learn_normal,
    check_post_fit_choice))


def checks_for(model: Detector, data: CheckData | None = None) -> Iterator[tuple[str, Callable[[], None]]]:
    """(name, check) for every check of ``model`` on ``data`` (default: synthetic data of its env), all
    sharing one :class:`Trial` (one fit)."""
    trial = Trial(model, data)
    for name, check in CHECKS:
        yield name, partial(check, trial)


def check_detector(model: Detector, data: CheckData | None = None) -> dict[str, str]:
    """Runs every check; AssertionError naming the first that fails. Returns the checks skipped as
    expected to fail (``_xfail_checks``), with why."""
    skipped = dict(type(model)._xfail_checks)
    for name, check in checks_for(model, data):
        if name in skipped:
            continue
        try:
            check()
        except AssertionError as err:
            raise AssertionError(f"{type(model).__name__} fails {name}: {err}") from err
    return skipped
