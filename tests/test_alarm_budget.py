"""Damage at the alarm budget: the attack stopped at each episode's alarm, on the shipped team."""

from __future__ import annotations

import numpy as np

from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.tools.lab.evaluation.alarm_budget import StopAtAlarm, wilson
from marlguard.tools.lab.generate import GenerateConfig, prepare

SEED, EPISODES = 7_000_123, 12


def _returns(team, attack) -> np.ndarray:
    cfg = RolloutConfig(episodes=EPISODES, seed=SEED, batch=EPISODES)
    return np.concatenate([b.summaries()["team_return"] for b in rollout(team, attack, cfg)])


def test_an_attack_stopped_before_it_starts_is_the_clean_team_and_never_stopped_is_the_attack():
    team, attack = prepare(GenerateConfig(env="spread", attack="random", rate=0.5))
    clean = _returns(team, None)
    attacked = _returns(team, attack)
    assert not np.allclose(clean, attacked)
    np.testing.assert_array_equal(_returns(team, StopAtAlarm(attack, {})), attacked)
    never = {SEED + k: -1 for k in range(EPISODES)}  # an alarm "before step 0": no override ever executes
    np.testing.assert_array_equal(_returns(team, StopAtAlarm(attack, never)), clean)
    half = {SEED + k: 12 for k in range(0, EPISODES, 2)}  # every other episode stopped after step 12
    got = _returns(team, StopAtAlarm(attack, half))
    np.testing.assert_array_equal(got[1::2], attacked[1::2])
    assert not np.array_equal(got[0::2], attacked[0::2])


def test_wilson_interval_brackets_the_proportion():
    lo, hi = wilson(3, 1000)
    assert lo < 0.003 < hi and lo >= 0 and hi < 0.01
    assert wilson(0, 10)[0] == 0.0
