"""The shared definitions (ARCHITECTURE.md, "Definitions"), checked on hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.streams import metrics, seeds


def test_team_return_definitions():
    assert metrics.team_return("spread", [-3.0, -6.0, -9.0]) == -6.0  # mean over agents
    assert metrics.team_return("deception", [10.0, 2.0, 3.5]) == 5.5  # good agents only, summed


def test_reward_drops():
    assert metrics.reward_drop(-10.0, -15.0) == 50.0
    assert metrics.reward_drop(8.0, 2.0) == 75.0
    assert metrics.normalised_drop(-10.0, -15.0, -20.0) == 0.5
    with pytest.raises(ValueError):
        metrics.reward_drop(0.0, 1.0)


def test_occupied_landmarks_counts_landmarks_with_an_agent_within_0_1():
    landmarks = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    agents = np.array([[0.05, 0.0], [0.0, 0.0], [1.0, 0.11]])  # two near landmark 0, one just outside landmark 1
    assert metrics.occupied_landmarks(agents, landmarks) == 1
    per_step = metrics.occupied_landmarks(np.stack([agents, landmarks]), np.stack([landmarks, landmarks]))
    assert per_step.tolist() == [1, 3]


def test_deception_distances_are_squared_and_use_the_right_agents():
    landmarks = np.array([[0.0, 0.0], [2.0, 0.0]])
    agents = np.array([[2.0, 0.0], [1.0, 0.0], [0.0, 3.0]])  # adversary sits on the target
    assert metrics.coop_dist(agents, landmarks, 1) == 1.0  # min over good agents of squared distance
    assert metrics.adversary_dist(agents, landmarks, 1) == 0.0
    m = metrics.episode_metrics("deception", agents[None], landmarks[None], np.array([1]))
    assert m == {"coop_dist": 1.0, "adversary_dist": 0.0}


def test_attack_rate_is_overridden_over_all_steps():
    assert metrics.attack_rate([True, False, False, True]) == 0.5
    assert metrics.attack_rate([]) == 0.0


def test_seed_ranges_are_disjoint_and_named():
    ranges = sorted(seeds.SEED_RANGES.values(), key=lambda r: r.start)
    assert all(a.stop <= b.start for a, b in zip(ranges, ranges[1:], strict=False))
    test = seeds.seed_range("detector_test")
    assert seeds.range_of(test.seed(5)) is test
    assert seeds.range_of(0) is None
    with pytest.raises(IndexError):
        test.seed(seeds.BLOCK)
    with pytest.raises(ValueError, match="unknown seed range"):
        seeds.seed_range("nope")
