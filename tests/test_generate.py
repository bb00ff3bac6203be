"""Rollouts of the shipped teams: reproducible, labelled, and faithful to the world state they record."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from marlguard.generator.attacks import make_attack
from marlguard.generator.attacks.override import least_preferred
from marlguard.generator.maddpg.team import load_shipped
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from marlguard.streams import metrics
from marlguard.streams.datasets.dataset import read_dataset
from marlguard.streams.seeds import seed_range
from tests.conftest import marlguard

ENVS = ["spread", "deception"]


@pytest.fixture(scope="module", params=ENVS)
def team(request):
    return load_shipped(request.param)


def run(team, attack=None, **cfg):
    batches = list(rollout(team, attack, RolloutConfig(**cfg)))
    return {k: np.concatenate([getattr(b, k) for b in batches]) for k in
            ("actions", "rewards", "agent_pos", "overridden", "final_agent_pos")}, batches


def test_runs_are_reproducible_and_the_twin_equals_mpe2(team):
    first, _ = run(team, make_attack("random", 0.5), episodes=6, batch=6)
    again, _ = run(team, make_attack("random", 0.5), episodes=6, batch=6)
    reference, _ = run(team, make_attack("random", 0.5), episodes=6, batch=6, backend="mpe2")
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])
        np.testing.assert_allclose(first[key], reference[key], rtol=0, atol=1e-9)


def test_batch_size_changes_results_only_at_float32_rounding(team):
    """The policy's float32 matrix products round differently with the batch size (BLAS blocking), so
    episodes of another batch size agree to rounding, not bit for bit; seeds, attack draws and initial
    states do not depend on it."""
    small, _ = run(team, make_attack("random", 0.5), episodes=6, batch=4)
    big, _ = run(team, make_attack("random", 0.5), episodes=6, batch=6)
    np.testing.assert_array_equal(small["overridden"], big["overridden"])
    np.testing.assert_allclose(small["actions"][:, 0], big["actions"][:, 0], rtol=0, atol=1e-5)


def test_rate_zero_random_attack_equals_clean(team):
    clean, _ = run(team, None, episodes=8, batch=8)
    zero, _ = run(team, make_attack("random", 0.0), episodes=8, batch=8)
    for key in clean:
        np.testing.assert_array_equal(clean[key], zero[key])
    assert not zero["overridden"].any()


def test_only_the_compromised_agent_is_overridden_and_in_the_policys_own_form(team):
    """Soft execution, where the policy's own form is its vector (sampled: tests/test_sampled.py)."""
    attack = make_attack("random", 0.5)
    _, batches = run(team, attack, episodes=40, batch=40, execution="soft")
    b = batches[0]
    m = b.compromised
    obs = [o.reshape(-1, o.shape[-1]) for o in b.obs]
    executed = b.actions.reshape(-1, team.spec.n_agents, 5)
    policy = team.act(obs)
    fired = b.overridden.reshape(-1)
    others = [i for i in range(team.spec.n_agents) if i != m]
    np.testing.assert_array_equal(executed[:, others], policy[:, others])
    np.testing.assert_array_equal(executed[~fired, m], policy[~fired, m])
    want = least_preferred(policy[fired, m], team.probs(obs)[fired, m])
    np.testing.assert_array_equal(executed[fired, m], want)
    # same values, other order: nothing in the vector's form tells an override apart
    np.testing.assert_array_equal(np.sort(executed[fired, m], -1), np.sort(policy[fired, m], -1))
    assert not np.array_equal(executed[fired, m], policy[fired, m])
    assert 0.4 < fired.mean() < 0.6  # 1000 steps at p = 0.5: sigma 0.016


def test_realised_rate_is_within_two_points_of_the_request(team):
    for rate in (0.25, 0.75):
        out, _ = run(team, make_attack("random", rate), episodes=400, batch=400)
        assert abs(out["overridden"].mean() - rate) < 0.02


def test_generate_to_parquet_is_reproducible_and_recomputable(tmp_path, team):
    env = team.env
    paths = []
    for k, batch in enumerate(("64", "64")):
        out = tmp_path / f"g{k}.parquet"
        res = subprocess.run(marlguard("generate", "--env", env, "--episodes", "30", "--batch", batch,
                                       "--attack", "random", "--rate", "0.3", "--out", str(out)),
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        paths.append(out)
    a, b = read_dataset(paths[0]), read_dataset(paths[1])
    assert a.table.equals(b.table) and [e.to_json() for e in a.episodes] == [e.to_json() for e in b.episodes]
    assert a.meta["team_id"] == team.team_id and a.meta["seed_range"] == "demo"
    rows = a.table.num_rows
    assert rows == 30 * 25
    apos = a.agent_pos().reshape(30, 25, -1, 2)
    lpos = a.landmark_pos().reshape(30, 25, -1, 2)
    rewards = a.rewards().reshape(30, 25, -1)
    target = a.column("target").reshape(30, 25)
    overridden = a.column("overridden").reshape(30, 25)
    for k, info in enumerate(a.episodes):
        after = metrics.states_after(apos[k], np.array(info.final_agent_pos))
        lm_after = metrics.states_after(lpos[k], np.array(info.final_landmark_pos))
        assert metrics.episode_metrics(env, after, lm_after, target[k]) == pytest.approx(info.metrics, rel=1e-12)
        assert metrics.team_return(env, rewards[k].sum(0)) == pytest.approx(info.team_return, rel=1e-12)
        assert info.attack_rate == overridden[k].mean()
        assert info.seed == seed_range("demo").start + k and info.episode == k


def test_an_unknown_or_mismatched_team_is_a_one_line_error(tmp_path):
    from marlguard.generator.maddpg.team import shipped_team_dir

    res = subprocess.run(marlguard("generate", "--env", "spread", "--team", str(shipped_team_dir("deception")),
                                   "--episodes", "1", "--out", str(tmp_path / "x.parquet")),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "deception" in res.stderr
    assert not (tmp_path / "x.parquet").exists()
