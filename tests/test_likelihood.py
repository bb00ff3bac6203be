"""`likelihood`, the black-box policy-likelihood detector: from clean sampled episodes alone it learns an action
distribution closer to the team's policy than the agents' action frequencies, its scores are the equations of
its docstring, attacked rows never train it, deception's adversary is never scored or blamed, and the
execution mode is read from the data. Tiny fits (the conformance suite runs it on soft data too)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from marlguard.detector.models.likelihood import Likelihood, tail_scores
from marlguard.detector.models.p_values import conditional_p_values, surprisal
from marlguard.detector.windows import windows_of
from marlguard.generator.maddpg.team import load_shipped
from marlguard.streams.datasets.dataset import read_dataset
from marlguard.streams.envspec import ACTION_DIM, env_spec
from marlguard.streams.seeds import seed_range
from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

TINY = {"hidden": 64, "epochs": 12, "batch": 256, "layers": 2}


def _generate(path, env, attack, rate, episodes, seed, execution="sampled"):
    generate_dataset(GenerateConfig(env=env, attack=attack, rate=rate, episodes=episodes, execution=execution,
                                    seed=seed, out=path))
    return windows_of(read_dataset(path))


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Per env: 160 clean sampled training episodes and 40 random white-box 25 % ones (training seeds)."""
    out, start, windows = tmp_path_factory.mktemp("likelihood"), seed_range("detector_train").start, {}
    for k, env in enumerate(("spread", "deception")):
        windows[env] = (_generate(out / f"{env}-clean.parquet", env, "none", 0.0, 160, start + 1000 * k),
                        _generate(out / f"{env}-attacked.parquet", env, "random", 0.25, 40, start + 1000 * k + 500))
    return windows


@pytest.fixture(scope="module")
def fitted(data):
    return {env: Likelihood(env=env, seed=1, **TINY).fit(clean.x, clean.mask) for env, (clean, _) in data.items()}


def _team_pi(env: str, x: np.ndarray, monitored) -> np.ndarray:
    spec = env_spec(env)
    offsets = np.concatenate([[0], np.cumsum(spec.obs_sizes)])
    pi, _ = load_shipped(env).policy([x[:, -1, offsets[i]:offsets[i + 1]] for i in range(spec.n_agents)])
    return np.asarray(pi)[:, list(monitored)]


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_learns_the_policy_from_clean_samples(env, data, fitted):
    model, (clean, attacked) = fitted[env], data[env]
    assert model.execution_ == "sampled"
    q = np.exp(model.log_q(attacked.x, attacked.mask))
    pi = _team_pi(env, attacked.x, model.monitored_)
    frequencies = model._actions(clean.x).mean(axis=0)  # (M, 5) each agent's clean action frequencies
    tv_q = 0.5 * np.abs(q - pi).sum(-1).mean()
    tv_freq = 0.5 * np.abs(frequencies[None] - pi).sum(-1).mean()
    assert tv_q < 0.85 * tv_freq, (tv_q, tv_freq)
    assert roc_auc_score(attacked.y, model.score(attacked.x, attacked.mask)) > 0.8


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_scores_are_the_docstring_equations(env, data, fitted):
    model, (_, attacked) = fitted[env], data[env]
    log_q, acts = model.log_q(attacked.x, attacked.mask), model._actions(attacked.x)
    s = np.maximum(0.0, -np.log(conditional_p_values(log_q, acts)))
    np.testing.assert_allclose(model.raw_scores(attacked.x, attacked.mask), s, rtol=0, atol=1e-12)
    calibrated, blamed = model.score_and_attribute(attacked.x, attacked.mask)
    # 1e-9: agent-rows at a calibration step are rescored by the torch reference (likelihood.GUARD), whose
    # s differs from the onnxruntime path's by float32 rounding, c by eps |ds| ~ 1e-11
    np.testing.assert_allclose(calibrated, tail_scores(model.table_, s).max(axis=1), rtol=0, atol=1e-9)
    assert set(np.unique(blamed)) <= set(model.monitored_.tolist()) | {-1}  # deception's adversary never
    c = tail_scores(model.table_, s)
    tied = (c == c.max(axis=1, keepdims=True)).sum(axis=1) > 1
    np.testing.assert_array_equal(blamed == -1, tied)  # nobody is blamed exactly where the top is a tie
    np.testing.assert_array_equal(blamed[~tied], model.monitored_[c.argmax(axis=1)][~tied])
    # the most likely action under q scores u = 1 exactly: -log u = 0
    top = np.eye(ACTION_DIM)[log_q.argmax(-1)]
    assert (conditional_p_values(log_q, top) == 1.0).all()


def test_without_calibration_the_score_is_minus_log_min_u(data):
    clean, attacked = data["spread"]
    model = Likelihood(env="spread", seed=1, agent_calibration=False, **TINY).fit(clean.x, clean.mask)
    u = conditional_p_values(model.log_q(attacked.x, attacked.mask), model._actions(attacked.x))
    np.testing.assert_allclose(model.score(attacked.x, attacked.mask), np.maximum(0.0, -np.log(u.min(axis=1))),
                               rtol=0, atol=1e-12)


def test_attacked_rows_never_train_it(data, fitted):
    clean, attacked = data["spread"]
    x, mask = np.concatenate([clean.x, attacked.x]), np.concatenate([clean.mask, attacked.mask])
    rows_clean = np.r_[np.ones(len(clean.x), bool), np.zeros(len(attacked.x), bool)]
    mixed = Likelihood(env="spread", seed=1, **TINY).fit(x, mask, clean=rows_clean)
    np.testing.assert_array_equal(mixed.score(attacked.x, attacked.mask),
                                  fitted["spread"].score(attacked.x, attacked.mask))


def test_deception_adversary_is_never_scored_or_blamed(data, fitted):
    model, (_, attacked) = fitted["deception"], data["deception"]
    spec = env_spec("deception")
    adversary = [i for i in range(spec.n_agents) if i not in spec.good_agents]
    assert adversary and set(model.monitored_.tolist()) == set(spec.good_agents)
    offsets = np.concatenate([[0], np.cumsum(spec.obs_sizes)])
    x = attacked.x.copy()
    rng = np.random.default_rng(0)
    for i in adversary:  # its observation and its executed action change: nothing the model says does
        x[..., offsets[i]:offsets[i + 1]] = rng.normal(size=x[..., offsets[i]:offsets[i + 1]].shape)
        act = slice(offsets[-1] + ACTION_DIM * i, offsets[-1] + ACTION_DIM * (i + 1))
        x[..., act] = np.eye(ACTION_DIM)[rng.integers(0, ACTION_DIM, x.shape[:2])]
    before, blamed = model.score_and_attribute(attacked.x, attacked.mask)
    after, _ = model.score_and_attribute(x, attacked.mask)
    np.testing.assert_array_equal(before, after)
    assert not np.isin(blamed, adversary).any()


def test_soft_data_is_read_as_soft(tmp_path):
    w = _generate(tmp_path / "soft.parquet", "spread", "none", 0.0, 20, seed_range("detector_train").start + 7000,
                  execution="soft")
    model = Likelihood(env="spread", seed=1, **TINY).fit(w.x, w.mask)
    assert model.execution_ == "soft"
    assert np.isfinite(model.score(w.x, w.mask)).all()


def test_ship_model_sets_takes_a_models_list(tmp_path):
    """A set of the likelihood alone, its primary named (the manifest says so)."""
    import json

    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.tools.lab.ship_model_sets import ShipConfig, ship_model_sets

    cfg = ShipConfig(envs=("spread",), epochs=1, episodes=12, out=tmp_path, execution="sampled",
                     models=("likelihood",), primary="likelihood", budgets={}, sets=("default",))
    (folder,) = ship_model_sets(cfg)
    ms = load_model_set(folder)
    assert list(ms.models) == ["likelihood"] and ms.primary == "likelihood"
    assert (ms.sequential.statistic, ms.sequential.base, ms.sequential.agents) == ("agent_cusum", "likelihood", [0, 1, 2])
    assert "--models likelihood --primary likelihood" in json.loads((folder / "manifest.json").read_text())["made_by"]


def test_the_surprisal_is_finite_where_the_p_value_underflows():
    """An executed primitive the model finds absurdly unlikely (log q < -745) has u = 0 in float64; its
    surprisal, computed in log space, stays finite, and equals -log u wherever u does not underflow."""
    log_q = np.log(np.array([[[0.7, 0.2, 0.05, 0.04, 0.01]]]))
    acts = np.eye(5)[[3]][None]
    np.testing.assert_allclose(surprisal(log_q, acts), -np.log(conditional_p_values(log_q, acts)), rtol=1e-12)
    absurd = np.array([[[0.0, -800.0, -900.0, -1.0, -2.0]]])
    s = surprisal(absurd, np.eye(5)[[2]][None])
    assert np.isfinite(s).all() and s[0, 0] > 800 and conditional_p_values(absurd, np.eye(5)[[2]][None])[0, 0] == 0.0
    assert surprisal(absurd, np.eye(5)[[0]][None])[0, 0] == 0.0  # the most likely primitive: exactly 0
