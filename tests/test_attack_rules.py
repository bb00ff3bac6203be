"""The attacks' building blocks: candidate overrides, the white-box counterfactual KL, calibration tables."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

from marlguard.generator.attacks import make_attack
from marlguard.generator.attacks.calibration import load_table, read_table, table_dir
from marlguard.generator.attacks.override import top_swaps
from marlguard.generator.attacks.world_kl import simulate_kl, teammates
from marlguard.generator.envs.backends import TwinBatch
from marlguard.generator.maddpg.team import load_shipped
from marlguard.generator.rollout.execution import sample
from marlguard.generator.rollout.loop import RolloutConfig, rollout
from tests.conftest import marlguard


def test_top_swaps_give_each_primitive_the_top_value_in_the_policys_form():
    rng = np.random.default_rng(0)
    a = rng.dirichlet(np.ones(5), size=50).astype(np.float32)
    cands, differs = top_swaps(a)
    assert cands.shape == (5, 50, 5)
    for k in range(5):
        assert np.all(np.argmax(cands[k], -1) == k)
        np.testing.assert_array_equal(np.sort(cands[k], -1), np.sort(a, -1))
    np.testing.assert_array_equal(differs, np.arange(5)[:, None] != np.argmax(a, -1)[None])


@pytest.mark.parametrize(("env", "execution", "horizon"),
                         [("spread", "soft", 2), ("deception", "soft", 2), ("deception", "sampled", 3)])
def test_batched_counterfactual_kl_equals_stepping_world_copies_one_by_one(env, execution, horizon):
    """After the override step the team plays its mean executed action: min(1, k pi) under soft execution,
    pi itself under sampled (E[e_K] = pi; deception's k = 2 tells the two apart from horizon 3 on, the first
    whose observations that action reaches)."""
    team = load_shipped(env)
    m = 0 if env == "spread" else 1
    world = TwinBatch(env, np.arange(6) + 7, 25)
    for _ in range(3):  # a few steps in, so velocities are not zero
        world.step(team.act(world.obs))
    executed = team.act(world.obs)
    if execution == "sampled":  # the step's one-hot draws
        executed = sample(team.probs(world.obs), np.random.default_rng(3).random(executed.shape[:2]))
    cands, _ = top_swaps(executed[:, m])
    ref = np.argmax(executed[:, m], -1)
    kl = simulate_kl(world, team, executed, m, cands, ref, horizon, execution)
    mean = team.act if execution == "soft" else (lambda o: team.probs(o).astype(np.float32))
    if execution == "sampled":  # the soft look-ahead, min(1, 2 pi), is another course
        assert not np.allclose(kl, simulate_kl(world, team, executed, m, cands, ref, horizon, "soft"))
    assert kl.shape == (5, 6) and np.all(kl[ref, np.arange(6)] == 0) and kl.max() > 0
    mates = teammates(team.spec, m)
    for k in range(5):
        copy, base = world.twin.copy(), world.twin.copy()
        joint = executed.copy()
        joint[:, m] = cands[k]
        obs, _ = copy.step(joint)
        ob, _ = base.step(executed)
        for _ in range(horizon - 1):
            obs, _ = copy.step(mean(obs))
            ob, _ = base.step(mean(ob))
        p, q = team.probs(obs)[:, mates], team.probs(ob)[:, mates]
        want = np.sum(p * (np.log(p + 1e-12) - np.log(q + 1e-12)), axis=(-1, -2))
        np.testing.assert_allclose(kl[k], np.maximum(want, 0), rtol=1e-5, atol=1e-9)


def test_a_table_interpolates_between_grid_rates_and_refuses_another_team_or_an_unreachable_rate():
    path = table_dir("soft") / "spread_stealthy_white_m0.json"
    t = read_table(path)
    assert np.all(np.diff(t.thresholds) <= 0)
    for r, b in zip(t.rates, t.thresholds, strict=True):
        assert t.threshold(r) == pytest.approx(b)
    mid = t.threshold((t.rates[2] + t.rates[3]) / 2)
    assert t.thresholds[3] <= mid <= t.thresholds[2]
    with pytest.raises(ValueError, match="reaches at most"):
        t.threshold(min(1.0, t.max_rate + 0.05))
    with pytest.raises(ValueError, match="calibrated for team"):
        load_table("spread", "stealthy", "white", 0, "0" * 64)


def test_the_planned_attack_brings_the_compromised_agent_to_the_target():
    team = load_shipped("deception")
    dist = {}
    for rate in (0.0, 1.0):
        b = next(rollout(team, make_attack("planned", rate), RolloutConfig(episodes=100, batch=100)))
        dist[rate] = np.linalg.norm(b.obs[1][:, -1, 0:2], axis=-1).mean()  # |target - p_m| at the last step
    assert dist[1.0] < 0.5 * dist[0.0]


def test_generate_refuses_unreachable_rates_and_missing_models_in_one_line(tmp_path):
    for args, words in ((("--attack", "stealthy", "--rate", "0.9"), "reaches at most"),
                        (("--attack", "timed", "--rate", "0.5", "--setting", "black", "--blackbox",
                          str(tmp_path / "none")), "manifest not found")):
        res = subprocess.run(marlguard("generate", "--env", "spread", "--episodes", "2", *args,
                                       "--out", str(tmp_path / "x.parquet")), capture_output=True, text=True, timeout=60)
        assert res.returncode == 2 and res.stderr.count("\n") == 1 and words in res.stderr, res.stderr


def test_calibrate_writes_a_table_and_manifest_for_the_team(tmp_path):
    res = subprocess.run(marlguard("calibrate", "--env", "deception", "--attack", "timed", "--episodes", "40",
                                   "--out", str(tmp_path), "--quiet"), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    team = load_shipped("deception")
    table = load_table("deception", "timed", "white", 1, team.team_id, root=tmp_path)
    assert len(table.rates) == len(table.realised) == len(table.thresholds) > 10
    manifest = json.loads((tmp_path / "manifest.json").read_text())["tables"]["deception_timed_white_m1.json"]
    assert manifest["team_id"] == team.team_id and manifest["seed_range"] == "attack_calibration"
    assert manifest["sha256"] == hashlib.sha256((tmp_path / "deception_timed_white_m1.json").read_bytes()).hexdigest()


def test_help_imports_neither_torch_nor_scikit_learn():
    """``marlguard --help`` and every subcommand's ``--help`` stay light: the attack registry lists names and
    flags without importing torch (the adversary's networks, the teams) or scikit-learn."""
    code = ("import sys\nfrom marlguard.tools import cli\n"
            "names = next(a.choices for a in cli.build_parser()._actions if a.dest == 'command')\n"
            "assert len(names) > 10, names\n"
            "for argv in [['--help']] + [[n, '--help'] for n in names]:\n"
            "    try:\n        cli.main(argv)\n    except SystemExit:\n        pass\n"
            "print('MODULES', *sorted({m.split('.')[0] for m in sys.modules}))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    modules = set(res.stdout.rsplit("MODULES", 1)[1].split())
    assert not modules & {"torch", "sklearn", "river"}, sorted(modules & {"torch", "sklearn", "river"})
