"""The white-box planning oracle (``generator/attacks/oracle.py``, ``rollout_plan.py``): it obeys the attack
protocol, and its planner plays the primitive of the lowest simulated team return."""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.generator.attacks import make_attack
from marlguard.generator.attacks.base import step_view
from marlguard.generator.attacks.checks import check_attack, shipped_team
from marlguard.generator.attacks.oracle import RolloutOracle
from marlguard.generator.attacks.rollout_plan import one_hot, team_reward
from marlguard.generator.envs.backends import make_batch
from marlguard.generator.rollout.execution import draws, sample
from marlguard.streams.errors import UsageError
from marlguard.streams.seeds import seed_range


def test_a_cheap_oracle_passes_the_attack_conformance_suite():
    """Every check of the suite (sampled execution, the only mode it is defined for), the planner made cheap
    (2 continuations, 2 steps ahead); the registered default runs with the slow tests."""
    results = check_attack(RolloutOracle, options={"samples": 2, "horizon": 2})
    assert len(results) == 7 and all(outcome == "passed" for _, outcome in results), results


def test_it_refuses_what_it_is_not():
    with pytest.raises(UsageError, match="no 'black' setting"):
        make_attack("oracle", 1.0, "black")
    with pytest.raises(UsageError, match="base"):
        make_attack("oracle", 1.0, base="psychic")
    with pytest.raises(UsageError, match="sampled execution only"):
        make_attack("oracle", 1.0).ready(shipped_team("deception"), "soft")


def _simulated_two_steps(world, joint: np.ndarray, m: int, c: int, spec) -> np.ndarray:
    """(B,) the team reward of steps t and t + 1 with agent m playing primitive c at t, on a copy of the
    worlds (what agent m does at t moves it from t + 2 on, so the reward of t + 1 is the first it changes;
    the actions at t + 1 move nothing before t + 2, any will do)."""
    twin = world.twin.copy()
    a = joint.copy()
    a[:, m] = one_hot(np.full(len(a), c))
    _, r0 = twin.step(a)
    _, r1 = twin.step(joint)
    return team_reward(spec, r0) + team_reward(spec, r1)


def test_with_a_one_step_horizon_it_plays_the_branch_of_the_lowest_simulated_return():
    """At a mid-episode state of fixed seeds, the oracle with horizon 1 picks, in every world, the primitive
    whose simulated return (computed here on twin copies, branch by branch) is lowest; a tie (no primitive
    changes the return) goes to the base's choice, so only worlds with a strict minimum are compared."""
    team = shipped_team("deception")
    seeds = np.arange(seed_range("detector_test").start + 900_000, seed_range("detector_test").start + 900_040)
    t_stop, spec = 9, team.spec
    world = make_batch("twin", "deception", seeds, 25)
    u = draws(seeds, spec.n_agents, 25)
    for t in range(t_stop):  # the clean team up to t_stop
        world.step(sample(team.probs(world.obs), u[:, :, t]))
    attack = make_attack("oracle", 1.0, horizon=1).ready(team, "sampled")
    attack.begin(spec, seeds, 25, "sampled")
    probs = team.probs(world.obs)
    joint = sample(probs, u[:, :, t_stop])
    fire, override = attack.decide(step_view(attack, t_stop, world.obs, probs, joint, world, team))
    m = attack.m_
    values = np.stack([_simulated_two_steps(world, joint, m, c, spec) for c in range(5)])  # (5, B)
    strict = np.sort(values, axis=0)[1] - values.min(axis=0) > 1e-9
    assert fire.all() and strict.sum() >= 10
    np.testing.assert_array_equal(np.argmax(override, -1)[strict], values.argmin(axis=0)[strict])
