"""The black-box attacker's learned action effect: exact on the real physics, shipped where it is used, and
the black-box counterfactual that uses it never reads the true policy, the team or the world."""

from __future__ import annotations

import numpy as np
import pytest

from marlguard.generator.attacks import make_attack
from marlguard.generator.blackbox import collect, load_shipped_blackbox
from marlguard.generator.blackbox.action_effect import fit_effect
from marlguard.generator.envs.twin import Twin
from marlguard.generator.maddpg.team import load_shipped
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from tests.guards import GuardedTeam


@pytest.fixture(scope="module")
def deception():
    return load_shipped("deception")


def test_fitted_effect_predicts_the_true_shift_two_steps_later(deception):
    """Fitted on 200 clean reconnaissance episodes (observations and sampled actions only), E_m (c - e) must
    equal the difference the real twin shows in every observation at t+2 between two actions of agent m at t
    (same state, the same joint actions otherwise), and nothing may differ at t+1."""
    effect = fit_effect(collect(deception, 200, execution="sampled", progress=False))
    assert effect.residual < 1e-3, effect.residual
    rng = np.random.default_rng(5)
    twins = [Twin("deception", n_worlds=32, episode_len=25, continuous=True) for _ in range(2)]
    for tw in twins:
        tw.reset(np.random.default_rng(11))
    for _ in range(3):  # a few steps in, so velocities are not zero
        joint = np.eye(5, dtype=np.float32)[rng.integers(0, 5, (32, 3))]
        for tw in twins:
            tw.step(joint)
    m = 1
    joint = np.eye(5, dtype=np.float32)[rng.integers(0, 5, (32, 3))]
    other = joint.copy()
    other[:, m] = np.eye(5, dtype=np.float32)[rng.integers(0, 5, 32)]
    later = np.eye(5, dtype=np.float32)[rng.integers(0, 5, (32, 3))]
    seen = []
    for tw, first in zip(twins, (joint, other), strict=True):
        o1, _ = tw.step(first)
        o2, _ = tw.step(later)
        seen.append((np.concatenate(o1, 1), np.concatenate(o2, 1)))
    np.testing.assert_allclose(seen[1][0], seen[0][0], atol=1e-6)  # a_t^m moves nothing at t+1
    np.testing.assert_allclose(seen[1][1] - seen[0][1], effect.shift(m, other[:, m] - joint[:, m]), atol=1e-4)


def test_shipped_sampled_deception_models_carry_the_effect(deception):
    models = load_shipped_blackbox("deception", deception.team_id, execution="sampled")
    assert models.effect is not None and models.effect.team_id == deception.team_id
    assert models.manifest["action_effect"]["sha256"]



def test_black_box_counterfactual_never_reads_the_true_policy_team_or_world(deception):
    """A real rollout of the black-box counterfactual with the learned effect: every view it gets holds no pi,
    no team and no world, and the true team's policy is never called while it decides; it fires (threshold
    0) with overrides of agent m only."""
    models = load_shipped_blackbox("deception", deception.team_id, execution="sampled")
    attack = make_attack("counterfactual", 0.5, "black", threshold=0.0).use_replica(models)
    team = GuardedTeam(deception)
    decide = attack.decide

    def watched(view):
        assert view.probs is None and view.team is None and view.world is None
        team.deciding = True
        try:
            return decide(view)
        finally:
            team.deciding = False

    attack.decide = watched
    cfg = RolloutConfig(episodes=8, seed=123, episode_len=10, batch=8, execution="sampled")
    batch = next(rollout(team, attack, cfg))
    assert batch.overridden.any()


def test_shifted_counterfactual_is_zero_for_the_executed_action_and_needs_the_effect(deception):
    """The shifted KL of the executed action against itself is 0 and some real change scores above 0; models
    without an effect refuse the shifted rule, and it is defined at horizon 2 only."""
    from marlguard.generator.attacks.override import top_swaps
    from marlguard.generator.rollout.execution import sample

    models = load_shipped_blackbox("deception", deception.team_id, execution="sampled")
    twin = Twin("deception", n_worlds=16, episode_len=25, continuous=True)
    obs = twin.reset(np.random.default_rng(2))
    probs, _ = deception.policy(obs)
    executed = sample(probs, np.random.default_rng(3).random((16, 3)))
    cands, differs = top_swaps(executed[:, models.m])
    got = models.counterfactual_kl(0, obs, cands, executed=executed[:, models.m], shifted=True)
    np.testing.assert_allclose(got[~differs], 0.0, atol=1e-9)
    assert got[differs].max() > 0.0
    with pytest.raises(ValueError, match="horizon 2"):
        models.counterfactual_kl(0, obs, cands, executed=executed[:, models.m], shifted=True, horizon=3)
    models.use_effect(None)
    with pytest.raises(ValueError, match="action effect"):
        models.counterfactual_kl(0, obs, cands, executed=executed[:, models.m], shifted=True)


def test_timing_check_ranking_reads_the_scores_it_is_given():
    """The ranking figures of the timing check: a rule equal to the white score ranks 1 and finds its whole
    top quarter; its reverse ranks -1 and finds none of it."""
    from marlguard.generator.blackbox.timing_check import ranking

    w = np.random.default_rng(0).random((40, 25))
    got = ranking({"white": w, "before": w * 3.0, "shifted": -w})
    assert got["before"]["spearman"] == pytest.approx(1.0) and got["before"]["top_quarter_overlap"] == 1.0
    assert got["shifted"]["spearman"] == pytest.approx(-1.0) and got["shifted"]["top_quarter_overlap"] == 0.0
    assert len(got["white"]["per_step_mean"]) == 25
