"""The shipped black-box models: made for the shipped teams, accurate on unseen episodes, and driving the
black-box randomly-timed attack end to end."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from marlguard.generator.attacks import RandomlyTimed
from marlguard.generator.attacks.override import least_preferred
from marlguard.generator.blackbox import collect, load_shipped_blackbox
from marlguard.generator.blackbox.evaluate import policy_figures
from marlguard.generator.blackbox.replica import kl
from marlguard.generator.maddpg.team import load_shipped
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams.datasets.dataset import read_dataset
from tests.conftest import marlguard

ENVS = ["spread", "deception"]


@pytest.fixture(scope="module", params=ENVS)
def shipped(request):
    team = load_shipped(request.param)
    return team, load_shipped_blackbox(request.param, team.team_id)


def test_shipped_models_record_their_team_and_held_out_figures(shipped):
    team, models = shipped
    assert models.team_id == team.team_id == models.manifest["team_id"]
    for key in ("command", "seed", "episodes", "wall_time_s", "sha256", "heldout"):
        assert key in models.manifest, key


def test_replica_beats_the_free_baselines_on_unseen_episodes(shipped):
    """Floor: on reconnaissance episodes never used in training, the replica must (a) pick the true
    policy's preferred action at least 10 points more often than the best constant guess (the most frequent
    action: what an observer gets without any model), and (b) be closer in KL to the true policy than the
    previous step's policy is (an observer who copies the last action), averaged over agents."""
    team, models = shipped
    man = models.manifest
    data = collect(team, 64, first=man["episodes"] + man["held_out_episodes"])
    figs = policy_figures(models, data, team)
    obs = [o.reshape(-1, o.shape[2]) for o in data.obs]
    true = team.probs(obs).reshape(data.episodes, data.length, team.n_agents, 5)
    top = true.argmax(-1)
    constant = np.mean([(top[..., i] == np.bincount(top[..., i].ravel(), minlength=5).argmax()).mean()
                        for i in range(team.n_agents)])
    copy_last = np.mean([kl(true[:, 1:, i], true[:, :-1, i]).mean() for i in range(team.n_agents)])
    assert figs["mean_argmax_agreement"] >= constant + 0.10, (figs, constant)
    assert figs["mean_kl_true_replica"] < copy_last, (figs, copy_last)


def run(team, attack, episodes=64, execution="soft"):
    cfg = RolloutConfig(episodes=episodes, seed=5_000_000, batch=episodes, execution=execution)
    return next(rollout(team, attack, cfg))


def test_black_box_overrides_rank_by_the_replica_not_the_true_policy(shipped):
    """Soft execution, where an override is the least-preferred transform of the policy's own vector (so the
    ranking it used can be read off the executed action); the replica is the soft one."""
    team, _ = shipped
    models = load_shipped_blackbox(team.env, team.team_id, execution="soft")
    white = run(team, RandomlyTimed(rate=1.0, setting="white"))
    black = run(team, RandomlyTimed(rate=1.0, setting="black").use_replica(models))
    m = models.m
    obs0 = [o[:, 0] for o in black.obs]  # step 0 is the same world in both runs
    probs, executed = team.policy(obs0)
    replica = models.probs(0, obs0[m])
    np.testing.assert_allclose(black.actions[:, 0, m], least_preferred(executed[:, m], replica), atol=1e-7)
    np.testing.assert_allclose(white.actions[:, 0, m], least_preferred(executed[:, m], probs[:, m]), atol=1e-7)
    differ = (np.argsort(replica, -1) != np.argsort(probs[:, m], -1)).any(-1)
    assert differ.any()
    assert (np.abs(black.actions[differ, 0, m] - white.actions[differ, 0, m]).max(-1) > 0).all()
    others = [i for i in range(team.n_agents) if i != m]
    np.testing.assert_allclose(black.actions[:, 0, others], executed[:, others], atol=1e-7)


def test_black_box_random_attack_runs_end_to_end_from_the_command(shipped, tmp_path):
    team, _ = shipped
    out = tmp_path / "black.parquet"
    res = subprocess.run(marlguard("generate", "--env", team.env, "--attack", "random", "--setting", "black",
                                   "--rate", "0.5", "--episodes", "8", "--out", str(out)), capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    table = read_dataset(out).table
    assert set(table.column("setting").to_pylist()) == {"black"}
    rate = np.mean(table.column("overridden").to_pylist())
    assert 0.3 < rate < 0.7


def test_an_override_reaches_the_teammates_only_from_the_second_step_on(shipped):
    """Why counterfactual_kl looks two steps ahead by default: in the true world agent m's action at t
    leaves every teammate's policy at t+1 unchanged (outside collisions), and changes it at t+2."""
    from marlguard.generator.blackbox.cf_check import swap_candidates, white_kl
    from marlguard.generator.envs.backends import TwinBatch

    team, models = shipped
    world = TwinBatch(team.env, np.arange(32) + 5_100_000, 25)
    _, executed = team.policy(world.obs)
    world.step(executed)  # one step in, so agents move
    _, executed = team.policy(world.obs)
    cands = swap_candidates(np.asarray(executed[:, models.m], np.float32))
    one = white_kl(world, team, executed, cands, models.m, models.teammates, horizon=1)
    two = white_kl(world, team, executed, cands, models.m, models.teammates, horizon=2)
    assert np.median(one) < 1e-9 < np.median(two)
