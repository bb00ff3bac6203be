"""The per-agent CUSUM (detector/models/agent_sequential.py): one statistic per monitored agent, h bounding
their union on clean episodes, one very surprising step enough to alarm, the crossing agent blamed; the
shipped sampled sets run it over their likelihood primary. Fast: synthetic scores and the shipped manifests."""

from __future__ import annotations

import json

import numpy as np
import pytest

from marlguard.detector.models.agent_sequential import MIN_EPISODES, AgentCusum, sequential_from_state
from marlguard.detector.models.sequential import Cusum, sequential_metrics
from marlguard.streams.errors import ArtifactError
from marlguard.streams.records import NO_AGENT

AGENTS = [0, 1, 2]


def _clean(seed: int, n: int = MIN_EPISODES, steps: int = 25):
    """Exp(1) per-agent scores (the likelihood's calibrated c on clean steps) of n episodes."""
    rng = np.random.default_rng(seed)
    episode, t = np.repeat(np.arange(n), steps), np.tile(np.arange(steps), n)
    return rng.exponential(1.0, (n * steps, len(AGENTS))), episode, t


def test_the_recursion_per_agent_on_a_hand_case_and_the_crossing_agent_is_blamed():
    det = AgentCusum("m", agents=[1, 2], k=1.0, h=2.5)
    z = np.array([[0.0, 2.0], [3.0, 1.5], [0.0, 2.0]])
    state, path = det.start(), []
    for row in z:
        state = det.advance(state, row)
        path.append(state)
    assert path == [(0.0, 1.0), (2.0, 1.5), (1.0, 2.5)]
    assert det.value(path[1]) == 2.0 and det.crossing_agent(path[1]) == 1
    assert det.alarms(np.vstack([z, [[4.0, 0.0]]]), np.zeros(4, int), np.arange(4)) == {0: 3}  # 1 + 4 - 1 > 2.5
    assert det.crossing_agent((3.0, 3.0)) == NO_AGENT  # a tie names nobody


def test_h_bounds_the_union_on_clean_episodes_and_one_surprising_step_alarms_at_once():
    det = AgentCusum("m", agents=AGENTS, drift_quantile=0.995, alpha=0.01).fit(*_clean(0))
    assert det.clean_episodes == MIN_EPISODES
    assert len(det.alarms(*_clean(0))) <= 0.01 * MIN_EPISODES  # the union over agents, on its own episodes
    assert len(det.alarms(*_clean(1))) <= 0.02 * MIN_EPISODES  # fresh clean episodes
    c, episode, t = _clean(2, n=200)
    y = np.zeros(len(t), bool)
    y[t == 7] = True  # one override at t = 7, on agent 2, far in its clean tail
    c[y, 2] = det.k + det.h + 1.0
    alarms = det.alarms(c, episode, t)
    m = sequential_metrics(alarms, y, episode, t, {}, 0)
    assert m["detected"] >= 0.95 and m["median_delay"] == 0.0


def test_the_drift_is_chosen_on_attacked_episodes_and_the_state_round_trips():
    clean = _clean(3)
    c, episode, t = _clean(4, n=100)
    y = (t % 4 == 1)
    c[y, 1] += 3.0  # a moderate, repeated signal on agent 1
    det = AgentCusum("m", agents=AGENTS).choose_drift(clean, (c, episode, t, y), grid=(0.9, 0.999))
    assert det.drift_quantile in (0.9, 0.999)
    back = sequential_from_state(json.loads(json.dumps(det.state())))
    assert isinstance(back, AgentCusum) and back.state() == det.state()
    old = sequential_from_state({"base": "p", "k": 1.0, "h": 2.0, "drift_quantile": 0.9, "alpha": 0.01})
    assert isinstance(old, Cusum)  # a manifest without "kind": the per-window CUSUM
    with pytest.raises(ArtifactError, match="unknown sequential detector"):
        sequential_from_state({"kind": "sprt", "base": "p"})


@pytest.mark.parametrize("env", ("spread", "deception"))
def test_the_shipped_sampled_sets_run_it_over_their_likelihood_primary(env):
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir

    manifest = json.loads((shipped_model_set_dir(env, "sampled") / "manifest.json").read_text())
    seq = sequential_from_state(manifest["sequential"])
    assert isinstance(seq, AgentCusum) and seq.base == manifest["primary"] == "likelihood"
    assert seq.clean_episodes >= MIN_EPISODES and seq.alpha <= 0.01 and seq.h > 0
    # issue 14: h bounds the clean rate with confidence, on >= 5000 clean validation episodes
    assert seq.confidence >= 0.95 and seq.clean_episodes >= 5000
    assert (seq.rho is None) == (seq.drift_quantile is not None)  # one increment: a drift or a mixture LR
    calibration = manifest["sequential_calibration"]
    assert all("seeds from 6" in line for line in calibration["clean"] + calibration["attacked"])  # validation


def test_a_per_agent_set_scores_each_model_once_and_hands_the_alarms_its_per_agent_scores():
    """ModelSet.score_all over the shipped spread set's likelihood: the score, the blamed agent and the
    per-agent scores (``agents``) are the model's own, from one pass."""
    from marlguard.detector.features import feature_size
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir
    from marlguard.streams.envspec import env_spec

    ms = load_model_set(shipped_model_set_dir("spread", "sampled"), models=["likelihood"])
    assert ms.agents_base == "likelihood"
    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, ms.window, feature_size(env_spec("spread")))).astype(np.float32)
    mask = np.ones((64, ms.window), np.float32)
    scores, blamed = ms.score_all(x, mask)
    model = ms.models["likelihood"]
    own, own_blamed = model.score_and_attribute(x, mask)
    assert np.array_equal(scores["likelihood"], own) and np.array_equal(blamed, own_blamed)
    assert np.array_equal(scores.agents, model.agent_scores(x, mask))
    assert np.array_equal(scores.agents.max(axis=1), own)


def test_the_mixture_increment_is_finite_for_every_finite_score():
    """z = log(1 - rho + rho lam e^{(1-lam) c}) grows like (1-lam) c and never overflows: a detector fed a huge
    (finite) score must not end on an infinite statistic."""
    det = AgentCusum("m", agents=[1, 2], rho=0.05, lam=0.2, drift_quantile=None, h=2.0)
    c = np.array([[0.0, 1.0], [10.0, 1e4]])
    z = det.surprisal(c)
    assert np.isfinite(z).all()
    assert z[1, 1] == pytest.approx(np.log(0.05 * 0.2) + 0.8 * 1e4)
    assert z[0, 0] == pytest.approx(np.log(1 - 0.05 + 0.05 * 0.2))
