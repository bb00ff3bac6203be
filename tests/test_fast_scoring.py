"""The fast inference paths give the reference paths' scores on the real shipped sets: the likelihood
primary on onnxruntime against its torch network, offline scoring of windows cut to the steps a set's
models read against whole windows. Small data (40 + 40 episodes), a few seconds."""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.detector.models.base import load_model
from marlguard.detector.modelsets.model_set import load_model_set
from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.detector.offline.scoring import score_dataset
from marlguard.detector.windows import windows_of
from marlguard.streams.datasets.dataset import concat_datasets, read_dataset
from marlguard.streams.seeds import seed_range
from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

TOL = 1e-5  # the brief's bound on any score of a fast path against its reference


def _dataset(folder, env, execution):
    start = seed_range("detector_validation").start
    parts = []
    for name, attack, rate in (("clean", "none", 0.0), ("random", "random", 0.5)):
        generate_dataset(GenerateConfig(env=env, attack=attack, rate=rate, episodes=40, seed=start + len(parts) * 40,
                                        execution=execution, out=folder / f"{env}-{execution}-{name}"))
        parts.append(read_dataset(folder / f"{env}-{execution}-{name}"))
    return concat_datasets(parts)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fast")
    return {(env, mode): _dataset(folder, env, mode) for env in ("spread", "deception") for mode in ("sampled",)}


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_the_likelihood_on_onnxruntime_scores_as_its_torch_network(env, data):
    model = load_model(shipped_model_set_dir(env, "sampled") / "likelihood")  # shipped under sampled only
    w = windows_of(data[env, "sampled"])
    fast_c, fast_blamed = model.score_and_attribute(w.x, w.mask)
    fast_log_q = model.log_q(w.x, w.mask)
    model.engine = "torch"
    ref_c, ref_blamed = model.score_and_attribute(w.x, w.mask)
    np.testing.assert_allclose(fast_log_q, model.log_q(w.x, w.mask), rtol=0, atol=1e-4)  # float32 logits
    np.testing.assert_allclose(fast_c, ref_c, rtol=0, atol=TOL)
    assert np.array_equal(fast_blamed, ref_blamed)
    assert np.array_equal(fast_c > model.threshold_, ref_c > model.threshold_)
    assert (ref_c > model.threshold_).any() and (fast_blamed >= 0).any()  # the data reaches the alarm region


def test_agent_rows_where_rounding_could_move_a_bin_are_the_ones_in_doubt():
    model = load_model(shipped_model_set_dir("spread", "sampled") / "likelihood")
    model.table_ = model.table_[:1]  # agent 0's table alone
    table = model.table_[0]
    gap = int(np.argmax(np.diff(table)))  # the widest step of agent 0's table
    mid = (table[gap] + table[gap + 1]) / 2
    s = np.array([[table[gap + 1]], [table[gap + 1] * (1 + 3e-6)], [mid], [0.0], [0.0], [mid]])
    log_q = np.log(np.array([[0.6, 0.1, 0.1, 0.1, 0.1]] * 4 + [[0.3, 0.3, 0.2, 0.1, 0.1]]
                            + [[0.2, 0.2 * (1 + 1e-6), 0.4, 0.1, 0.1]]))[:, None]
    acts = np.zeros_like(log_q)
    acts[..., 0] = 1.0
    # at a step, a rounding beside it, midway between two steps; s = 0 with a clear argmax, s = 0 at a tie;
    # midway, but another primitive within a rounding of the executed one (whether it counts in u)
    assert model._in_doubt(s, log_q, acts)[:, 0].tolist() == [True, True, False, False, True, True]


def test_the_surprisal_from_logits_is_the_surprisal_of_log_q():
    from marlguard.detector.models.p_values import surprisal, surprisal_from_logits

    rng = np.random.default_rng(0)
    z = rng.normal(size=(2000, 5)) * 4 + rng.normal(size=(2000, 1)) * 50  # a shift per row
    z[0] = [-2000.0, 0.0, 1.0, 2.0, 3.0]  # q(a) underflows: still finite
    z[1] = [1.0, 1.0 + 1e-7, 0.0, 0.0, 0.0]  # a near tie
    acts = np.eye(5)[rng.integers(0, 5, len(z))]
    acts[:2] = np.eye(5)[0]
    log_q = z - (z.max(axis=1, keepdims=True) + np.log(np.exp(z - z.max(axis=1, keepdims=True)).sum(axis=1, keepdims=True)))
    s, tie = surprisal_from_logits(z, acts, 1e-5)
    np.testing.assert_allclose(s, surprisal(log_q, acts), rtol=1e-12, atol=1e-12)
    assert np.isfinite(s[0]) and s[0] > 1000 and tie.tolist()[:2] == [False, True] and tie.sum() < 10


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_scoring_windows_of_the_steps_read_gives_the_whole_windows_scores(env, data):
    ms = load_model_set(shipped_model_set_dir(env, "sampled"), ["likelihood"])
    assert ms.steps_read == 1 < ms.window
    scores, _, blamed, _ = score_dataset(data[env, "sampled"], ms)
    w = windows_of(data[env, "sampled"], ms.window)
    model = ms.models["likelihood"]
    model.engine = "torch"
    ref, ref_blamed = model.score_and_attribute(w.x, w.mask)
    np.testing.assert_allclose(scores["likelihood"], ref, rtol=0, atol=TOL)
    assert np.array_equal(blamed, ref_blamed)


@pytest.mark.parametrize("name", ["knn", "svm"])
@pytest.mark.parametrize("env", ["spread", "deception"])
def test_the_sklearn_models_fast_forms_give_the_pipelines_scores(env, name, data):
    model = load_model(shipped_model_set_dir(env, "sampled") / name)
    w = windows_of(data[env, "sampled"])
    fast = model.score(w.x, w.mask)
    model.fast = False
    ref = model.score(w.x, w.mask)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=0 if name == "knn" else 1e-10)  # KNN: the same votes
    assert len(np.unique(ref)) > 3  # votes of many kinds, not a constant


def test_knn_rows_in_doubt_are_scored_by_scikit_learn(data, monkeypatch):
    from marlguard.detector.models import knn_index

    model = load_model(shipped_model_set_dir("spread", "sampled") / "knn")
    w = windows_of(data["spread", "sampled"])
    pca = model.estimator_.steps[0][1]
    from marlguard.detector.models.sklearn_base import flatten

    monkeypatch.setattr(knn_index, "EPS32", 1e6)  # every row a near tie: all of them go to the reference
    fast = model.score(w.x, w.mask)
    assert model.index_[1].vote(pca.transform(flatten(model.norm_, w.x, w.mask)))[1].all()
    model.fast = False
    np.testing.assert_array_equal(fast, model.score(w.x, w.mask))


def test_online_hst_reads_the_last_step_only(data):
    model = load_model(shipped_model_set_dir("spread", "sampled") / "online_hst")
    w = windows_of(data["spread", "sampled"])
    assert model.steps_read == 1
    np.testing.assert_array_equal(model.score(w.x[:500, -1:], w.mask[:500, -1:]), model.score(w.x[:500], w.mask[:500]))


def test_int8_is_an_opt_in_approximation_and_float32_stays_the_default(data):
    import pickle

    from marlguard.detector.models.likelihood import Likelihood
    from marlguard.detector.models.onnx_mlp import OnnxMLP

    model = load_model(shipped_model_set_dir("spread", "sampled") / "likelihood")
    w = windows_of(data["spread", "sampled"], 1)
    exact_c, exact_lq = model.score(w.x, w.mask), model.log_q(w.x, w.mask)
    model.precision = "int8"
    approx_c, approx_lq = model.score(w.x, w.mask), model.log_q(w.x, w.mask)
    assert model.onnx_.precision == "int8" and pickle.loads(pickle.dumps(model.onnx_)).precision == "int8"
    assert 1e-3 < np.abs(approx_lq - exact_lq).max() < 5.0  # quantised: moved, but the same network
    assert not np.array_equal(approx_c, exact_c)  # an approximation, never the model's scores
    del model.precision
    assert Likelihood.precision == "float32"
    np.testing.assert_array_equal(model.score(w.x, w.mask), exact_c)  # back on float32: the session rebuilt
    with pytest.raises(ValueError, match="precision"):
        OnnxMLP(model.onnx_.weights, precision="int4")
