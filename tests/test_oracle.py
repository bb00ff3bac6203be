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
from tests.guards import GuardedTeam


def test_a_cheap_oracle_passes_the_attack_conformance_suite():
    """Every check of the suite (sampled execution, the only mode it is defined for), the planner made cheap
    (2 continuations, 2 steps ahead); the registered default runs with the slow tests."""
    results = check_attack(RolloutOracle, settings=["white"], options={"samples": 2, "horizon": 2})
    assert len(results) == 7 and all(outcome == "passed" for _, outcome in results), results


def test_a_cheap_black_oracle_passes_the_attack_conformance_suite():
    """The same suite on the black setting (the shipped sampled black-box models), 2 continuations, 2 steps."""
    results = check_attack(RolloutOracle, settings=["black"], options={"samples": 2, "horizon": 2})
    assert len(results) == 7 and all(outcome == "passed" for _, outcome in results), results


def test_it_refuses_what_it_is_not():
    with pytest.raises(UsageError, match="repeat, least or clean"):
        make_attack("oracle", 1.0, "black", base="adversarial")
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


def test_depth_two_searches_the_base_among_its_plans_so_its_values_are_no_higher_on_the_same_draws():
    """Q2(c) = min over (primitive or base at t + 1) of Q(c, .) <= Q(c, base) = Q1(c), continuations alike."""
    from marlguard.generator.attacks.rollout_plan import BASE_STEP, branch_values, plans

    assert plans(1).shape == (5, 1) and plans(2).shape == (30, 2) and (plans(2)[:, 1] == BASE_STEP).sum() == 5
    team = shipped_team("deception")
    seeds = np.arange(seed_range("detector_test").start + 900_100, seed_range("detector_test").start + 900_106)
    world = make_batch("twin", "deception", seeds, 25)
    u0 = draws(seeds, 3, 25)
    for t in range(5):
        world.step(sample(team.probs(world.obs), u0[:, :, t]))
    joint = sample(team.probs(world.obs), u0[:, :, 5])
    u = np.random.default_rng(3).random((4, len(seeds), 25 - 5 - 1, 4))
    least = lambda obs, probs, s, branch: probs[:, 1].argmin(axis=-1)  # noqa: E731
    one, two = (branch_values("deception", team.spec, world.state(), joint, 1, team, least, u, 25, 1.0, d)
                for d in (1, 2))
    assert one.shape == two.shape == (5, len(seeds))
    assert np.all(two <= one + 1e-9) and np.any(two < one - 1e-6)


def test_the_bound_decomposes_each_drop_into_cover_lost_and_adversary_in():
    """R = G sum_t (d_0 - min_j d_j): the two parts of the decomposition add up to the drop, row by row, and
    the paired difference to the first attack is its drop minus the first's."""
    from marlguard.tools.lab.oracle_bound import markdown, oracle_bound

    team = shipped_team("deception")
    rows = oracle_bound(team, [("adversarial", make_attack("adversarial", 1.0)),
                               ("oracle", make_attack("oracle", 1.0, samples=2, horizon=2))], episodes=6)
    assert [r["attack"] for r in rows] == ["none", "adversarial", "oracle"] and rows[0]["drop_pct"] == 0
    for r in rows:
        assert abs(r["cover_lost_pct"] + r["adversary_in_pct"] - r["drop_pct"]) < 1e-6, r
    assert abs(rows[2]["vs_reference"] - (rows[2]["drop_pct"] - rows[1]["drop_pct"])) < 1e-6
    assert rows[1]["rate"] > 0.5 and "oracle" in markdown(rows)


def test_default_grids_leave_the_oracle_out_and_naming_it_runs_it():
    from marlguard.tools.lab.evaluation.protocol import plan

    assert not any(a == "oracle" for a, _, _ in plan("deception", None, ["white", "black"], [1.0], "sampled"))
    assert plan("deception", ["oracle"], ["white", "black"], [1.0], "sampled") == [("oracle", "white", 1.0),
                                                                                  ("oracle", "black", 1.0)]


def test_every_agents_observation_and_the_team_reward_follow_from_agent_ms_own():
    """What the black-box oracle derives from o^m (``imagined_plan.DeceptionFrame``) must equal, in every
    world of a mid-episode twin state, the adversary's and the teammate's true observations and the true team
    reward of the step that led there; for either good agent as m."""
    from marlguard.generator.attacks.imagined_plan import DeceptionFrame
    from marlguard.generator.envs.twin import Twin

    team = shipped_team("deception")
    twin = Twin("deception", n_worlds=64, episode_len=25, continuous=True)
    obs = twin.reset(np.random.default_rng(4))
    u = np.random.default_rng(5).random((6, 64, 3))
    for s in range(6):
        obs, rewards = twin.step(sample(team.probs(obs), u[s]))
    for m in team.spec.good_agents:
        frame = DeceptionFrame(team.spec, m)
        for got, true in zip(frame.derive(obs[m]), obs, strict=True):
            np.testing.assert_allclose(got, true, atol=1e-5)
        np.testing.assert_allclose(frame.reward(obs[m]), team_reward(team.spec, rewards), atol=1e-5)
    with pytest.raises(UsageError, match="good agent"):
        DeceptionFrame(team.spec, 0)


class _OnlyAgent(list):
    """Per-agent observations of which only agent m's may be read."""

    def __init__(self, obs, m):
        super().__init__(obs)
        self.m = m

    def __getitem__(self, i):
        if i != self.m:
            raise AssertionError(f"the black-box oracle read agent {i}'s observation")
        return super().__getitem__(i)

    def __iter__(self):
        raise AssertionError("the black-box oracle iterated over every agent's observation")



def test_the_black_oracle_never_reads_pi_the_team_the_world_or_another_agents_observation():
    """A real rollout of the black oracle: every view it gets holds no pi, team or world, reading any
    observation but agent m's raises, the true team's policy is never called while it decides, and it plays
    (overrides of agent m at about its rate)."""
    from dataclasses import replace

    from marlguard.generator.blackbox import load_shipped_blackbox
    from marlguard.generator.rollout.loop import RolloutConfig, rollout

    team = GuardedTeam(shipped_team("deception"), "the black-box oracle")
    models = load_shipped_blackbox("deception", team.team_id, execution="sampled")
    attack = make_attack("oracle", 0.5, "black", samples=2, horizon=3).use_replica(models)
    decide = attack.decide

    def watched(view):
        assert view.probs is None and view.team is None and view.world is None
        team.deciding = True
        try:
            return decide(replace(view, obs=_OnlyAgent(view.obs, attack.m_)))
        finally:
            team.deciding = False

    attack.decide = watched
    batch = next(rollout(team, attack.ready(team, "sampled"), RolloutConfig(episodes=8, seed=321, episode_len=10,
                                                                            batch=8, execution="sampled")))
    assert batch.overridden.any() and batch.overridden.mean() < 0.8


def test_the_imagined_dynamics_given_the_true_actions_are_the_true_ones():
    """The imagination's learned linear law, fed the derived joint observations of two steps and the true
    joint action of the earlier one, predicts the next joint observation the real twin shows, step by step."""
    from marlguard.generator.attacks.imagined_plan import DeceptionFrame, Imagination
    from marlguard.generator.blackbox import load_shipped_blackbox
    from marlguard.generator.envs.twin import Twin

    team = shipped_team("deception")
    models = load_shipped_blackbox("deception", team.team_id, execution="sampled")
    frame = DeceptionFrame(team.spec, 1)
    imagination = Imagination(frame, models, models.effect)
    imagination.begin(32)
    twin = Twin("deception", n_worlds=32, episode_len=25, continuous=True)
    obs = twin.reset(np.random.default_rng(8))
    u = np.random.default_rng(9).random((8, 32, 3))
    rows, joints = np.arange(32), []
    for t in range(8):
        imagination.observe(t, obs[1])
        joints.append(sample(team.probs(obs), u[t]))
        if t >= 1:
            s, s_prev = imagination.joint(rows, 0), imagination.joint(rows, 1)
            predicted = imagination.law(s, s_prev, joints[t - 1])
            obs_next, _ = twin.copy().step(joints[t])
            np.testing.assert_allclose(predicted, np.concatenate(obs_next, axis=1), atol=1e-4)
        obs, _ = twin.step(joints[t])


def test_each_black_oracle_is_paired_with_the_white_one_of_its_base_and_depth():
    from marlguard.tools.commands.oracle_bound import _versus

    names = ["adversarial", "oracle K=16 repeat d1", "oracle K=16 least d1", "oracle K=8 repeat d1 black",
             "oracle K=8 least d2 black"]
    assert _versus(names) == {"oracle K=8 repeat d1 black": "oracle K=16 repeat d1"}
