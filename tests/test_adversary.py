"""The adversarial policy: its ranking distribution, its starting point, training on both grounds, storage,
the command, and what the shipped policies do to the shipped teams."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from marlguard.generator.adversary import AdversaryLoadError, AdversaryNet, PPOConfig, load, save, train
from marlguard.generator.adversary.policy import plackett_luce_logp
from marlguard.generator.attacks import make_attack
from marlguard.generator.attacks.override import by_order, least_preferred
from marlguard.generator.maddpg.team import load_shipped
from marlguard.generator.rollout.effect import effects
from marlguard.streams.seeds import seed_range

TINY = PPOConfig(iterations=2, worlds=16, minibatch=64)


@pytest.fixture(scope="module")
def spread():
    return load_shipped("spread")


def test_plackett_luce_is_a_distribution_over_the_120_orders():
    scores = torch.tensor([[0.3, -1.2, 2.0, 0.0, 0.7]])
    orders = torch.tensor(list(itertools.permutations(range(5))))
    logp = plackett_luce_logp(scores.expand(len(orders), 5), orders)
    assert torch.exp(logp).sum().item() == pytest.approx(1.0, abs=1e-5)
    best = orders[torch.argmax(logp)]
    assert best.tolist() == torch.argsort(scores[0], descending=True).tolist()


def test_untrained_policy_is_the_least_preferred_rule(spread):
    """f_theta starts at 0 and w at 1, so the mode reverses pi's order: the least-preferred override."""
    rng = np.random.default_rng(0)
    net = AdversaryNet(spread.spec.obs_sizes, 0)
    pi = rng.dirichlet(np.ones(5), size=64)
    executed = pi.astype(np.float32)
    obs = rng.normal(size=(64, spread.spec.obs_sizes[0])).astype(np.float32)
    x = net.actor_input(obs, pi, np.zeros(64), np.full(64, 0.5))
    np.testing.assert_array_equal(by_order(executed, net.mode(x)), least_preferred(executed, pi))


@pytest.mark.parametrize(("setting", "objective"), [("white", "kl"), ("black", "kl"), ("black", "deviation"),
                                                   ("black", "own-reward")])
def test_training_runs_and_round_trips(spread, setting, objective, tmp_path):
    models = None
    if setting == "black":
        from marlguard.generator.blackbox import load_shipped_blackbox

        models = load_shipped_blackbox("spread", spread.team_id)
    cfg = PPOConfig(**{**TINY.as_dict(), "objective": objective})
    net, history = train(spread, setting, cfg=cfg, models=models)
    assert len(history) == 2 and all(np.isfinite(h["episode_reward"]) for h in history)
    save(net, tmp_path, "spread", setting, spread.team_id, {"note": "test"})
    again = load(tmp_path, "spread", setting, 0, spread.team_id)
    x = net.actor_input(np.ones((4, 18), np.float32), np.full((4, 5), 0.2), np.zeros(4), np.ones(4))
    np.testing.assert_array_equal(again.mode(x), net.mode(x))
    with pytest.raises(AdversaryLoadError, match="trained against team"):
        load(tmp_path, "spread", setting, 0, "0" * 64)
    with pytest.raises(AdversaryLoadError, match="train-adversary"):
        load(tmp_path, "spread", setting, 1, spread.team_id)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["manifest.json", f"{setting}-agent0.pt"])  # whole
    assert {"note", "versions", "created_at"} <= set(again.manifest)
    pt = tmp_path / f"{setting}-agent0.pt"
    pt.write_bytes(pt.read_bytes()[:-10] + b"0123456789")
    with pytest.raises(AdversaryLoadError, match="checksum mismatch"):
        load(tmp_path, "spread", setting, 0, spread.team_id)


def test_command_writes_policy_manifest_and_damage(tmp_path):
    out = tmp_path / "adv"
    done = subprocess.run([sys.executable, "-m", "marlguard.tools.cli", "train-adversary", "--env", "deception",
                           "--setting", "white", "--iterations", "2", "--worlds", "16", "--eval-episodes", "20",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    man = json.loads((out / "manifest.json").read_text())["white-agent1.pt"]
    assert man["iterations_run"] == 2 and man["team_id"] == load_shipped("deception").team_id
    assert [row["rate"] for row in man["damage"]] == [0.25, 0.5, 1.0]
    assert "reward drop" in done.stdout


def test_missing_policy_is_a_one_line_refusal(tmp_path):
    done = subprocess.run([sys.executable, "-m", "marlguard.tools.cli", "generate", "--env", "spread", "--attack",
                           "adversarial", "--rate", "0.5", "--adversary", str(tmp_path), "--episodes", "2",
                           "--out", str(tmp_path / "x.parquet")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "no white-box adversarial policy for agent 0" in done.stderr


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_shipped_white_policy_beats_its_starting_rule(env):
    """The shipped white-box policy, trained from the least-preferred rule with the true reward, does more
    damage than that rule (the randomly-timed attack) at rate 1, paired on held-out episodes."""
    team = load_shipped(env)
    seed = seed_range("detector_test").start + 700_000  # seeds neither training nor the sweeps saw
    rows = effects(team, [("random", "white", 1.0), ("adversarial", "white", 1.0)], episodes=1000, seed=seed)
    rnd, adv = rows[2], rows[3]
    assert make_attack("adversarial", 1.0).name == adv.attack
    assert adv.team_return < rnd.team_return, (adv.team_return, rnd.team_return)


@pytest.mark.parametrize("objective", ["kl", "deviation"])
def test_imagined_surrogate_is_zero_exactly_when_nothing_is_overridden(spread, objective):
    """Branch A and the clean branch B are the same imagination until the attack fires: a surrogate reward
    that is not exactly 0 without overrides would reward model noise; with overrides it must move."""
    from marlguard.generator.adversary.training import make_ground
    from marlguard.generator.blackbox import load_shipped_blackbox

    models = load_shipped_blackbox("spread", spread.team_id)
    ground = make_ground(spread, "black", 0, 25, models, objective)
    rng = np.random.default_rng(1)
    for fire_rate, check in ((0.0, lambda r: np.all(r == 0.0)), (1.0, lambda r: r.sum() > 0.0)):
        ground.reset(32, rng)
        total = np.zeros(32)
        for _ in range(6):
            _, pi_m, executed_m = ground.view()
            total += ground.step(least_preferred(executed_m, pi_m), rng.random(32) < fire_rate)
        assert check(total), (fire_rate, total)


def test_interactive_ground_ranks_with_the_replica_and_pays_agent_ms_own_reward(spread):
    """The interactive black-box ground never hands the policy the true pi_m: what it ranks by is the replica's
    (which differs from pi), and its reward is minus agent m's own reward in the real world (checked against
    a third twin stepped with the same joint actions from the same initial states)."""
    from marlguard.generator.adversary.training import make_ground
    from marlguard.generator.blackbox import load_shipped_blackbox
    from marlguard.generator.envs.twin import Twin

    models = load_shipped_blackbox("spread", spread.team_id)
    black = make_ground(spread, "black", 1, 25, models, "own-reward")
    white = make_ground(spread, "white", 1, 25)
    for ground in (black, white):
        ground.reset(16, np.random.default_rng(3))
    twin = Twin("spread", n_worlds=16, episode_len=25, continuous=True)
    twin.reset(np.random.default_rng(3))
    rng = np.random.default_rng(4)
    for _ in range(4):
        (_, pi_b, ex_b), (_, pi_w, ex_w) = black.view(), white.view()
        np.testing.assert_array_equal(ex_b, ex_w)
        assert np.abs(pi_b - pi_w).max() > 1e-3  # the replica, not the true policy
        fire = rng.random(16) < 0.5
        override = np.roll(ex_b, 1, axis=1)
        joint = black.executed.copy()
        joint[fire, 1] = override[fire]
        _, rewards = twin.step(joint)
        np.testing.assert_allclose(black.step(override, fire), -rewards[:, 1])
        white.step(override, fire)
