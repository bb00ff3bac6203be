"""The clean-episode budget of the per-agent CUSUM (detector/models/episode_budget.py) and its mixture-LR
increment and vectorised offline path (detector/models/agent_sequential.py). Fast: synthetic scores."""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.detector.models.agent_sequential import AgentCusum
from marlguard.detector.models.episode_budget import allowed_alarms, budget_threshold, cp_upper
from marlguard.detector.models.sequential import crossings


@pytest.mark.parametrize("n", (2200, 20000))
def test_the_clopper_pearson_bound_matches_its_closed_form_at_zero_and_binds_the_count(n):
    assert cp_upper(0, n) == pytest.approx(1.0 - 0.05 ** (1.0 / n), abs=1e-8)  # P(X = 0) = (1 - u)^n = 0.05
    x = allowed_alarms(n, 0.01)
    assert x < 0.01 * n and cp_upper(x, n) <= 0.01 < cp_upper(x + 1, n)
    assert allowed_alarms(n, 0.01, confidence=0.0) == int(0.01 * n)  # the sample rate
    assert allowed_alarms(100, 0.01) == 0  # too few episodes to bound 1 %: h is their largest peak


def test_the_threshold_lets_exactly_the_allowed_count_of_episodes_alarm():
    peaks = np.random.default_rng(0).exponential(1.0, 20000)
    h = budget_threshold(peaks, 0.01)
    assert (peaks > h).sum() == allowed_alarms(len(peaks), 0.01) == 176  # 0.88 %: its bound 0.997 %
    assert (peaks > budget_threshold(peaks, 0.01, confidence=0.0)).sum() == 200


def test_the_mixture_increment_is_the_log_likelihood_ratio_of_a_beta_alternative():
    det = AgentCusum("m", agents=[0], rho=0.1, lam=0.05)
    c = np.array([[0.0], [1.0], [8.0]])
    p = np.exp(-c)
    want = np.log(0.9 + 0.1 * 0.05 * p ** (0.05 - 1.0))  # (1 - rho) + rho * lam p^(lam - 1) over U(0, 1)
    assert np.allclose(det.surprisal(c), want)
    assert det.surprisal(np.zeros((1, 1)))[0, 0] < 0 < det.surprisal(np.full((1, 1), 4.0))[0, 0]


@pytest.mark.parametrize("kw", ({"k": 1.5, "h": 3.0}, {"rho": 0.1, "lam": 0.05, "h": 1.0}))
def test_the_vectorised_offline_alarms_are_the_live_recursions_crossings(kw):
    rng = np.random.default_rng(1)
    lengths = rng.integers(1, 30, 300)
    episode = np.repeat(np.arange(300), lengths)
    t = np.concatenate([np.arange(n) for n in lengths])
    c = rng.exponential(1.0, (len(t), 3))
    shuffle = rng.permutation(len(t))
    c, episode, t = c[shuffle], episode[shuffle], t[shuffle]
    det = AgentCusum("m", agents=[0, 1, 2], **kw)
    live = {int(episode[r]): int(t[r]) for r, _, _ in crossings(det, det.surprisal(c), episode, t)}
    assert det.alarms(c, episode, t) == live and 10 < len(live) < 300


class _Stub:
    """A sequential detector whose alarms are set by hand per candidate ``d`` (choose's logic alone)."""

    k = h = 0.0

    def __init__(self, alarms_of):
        self.alarms_of, self.d = alarms_of, None

    def fit(self, *clean):
        return self

    def alarms(self, c, episode, t):
        return self.alarms_of[self.d]


def test_the_delay_bound_holds_in_every_attacked_group_not_only_pooled():
    from marlguard.detector.models.sequential import choose

    episode, t = np.repeat(np.arange(10), 10), np.tile(np.arange(10), 10)
    y, group = t >= 2, (episode >= 7).astype(int)  # first override at t = 2; group 1: episodes 7..9
    fast_then_late = {e: 2 if e < 7 else 5 for e in range(10)}  # all detected; group 1's median delay 3
    prompt_but_fewer = {e: 2 for e in range(9)}  # 9 of 10 detected, delay 0 everywhere
    det = _Stub({0: fast_then_late, 1: prompt_but_fewer})
    attacked = (None, episode, t, y, group)
    assert choose(det, (), attacked, [{"d": 0}, {"d": 1}], max_delay=1.0).d == 1
    assert choose(det, (), attacked[:4], [{"d": 0}, {"d": 1}], max_delay=1.0).d == 0  # pooled median 0
