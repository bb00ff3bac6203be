"""The black-box attacker's models: faithful action decoding, one normalisation at training and attack
time, safe team-checked persistence, a stateful replica and the counterfactual estimate."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from marlguard.generator.blackbox import ActionCodec, BlackBoxLoadError, FitConfig, collect, fit, load, save
from marlguard.generator.blackbox.bc_model import fit_scale
from marlguard.generator.blackbox.fit import transition_pairs
from marlguard.generator.blackbox.windows import episode_windows
from marlguard.generator.maddpg.team import load_shipped
from tests.conftest import marlguard

ENVS = ["spread", "deception"]
TINY = FitConfig(hidden=16, head_hidden=8, transition_hidden=16, bc_epochs=1, transition_epochs=1)


@pytest.fixture(scope="module", params=ENVS)
def tiny(request, tmp_path_factory):
    """A team, small reconnaissance data (train + held-out) and quickly trained models saved to disk."""
    team = load_shipped(request.param)
    data = collect(team, 48)
    train, held = data.split(8)
    out = tmp_path_factory.mktemp(f"bb-{request.param}")
    save(fit(train, TINY), out)
    return team, train, held, out


@pytest.mark.parametrize("env", ENVS)
def test_the_policy_is_read_back_from_executed_actions(env):
    """Under soft execution the executed action is an invertible map of pi (the attacker's strongest case):
    sampled execution shows one draw, from which pi cannot be read back."""
    team = load_shipped(env)
    data = collect(team, 16, execution="soft")
    codec = ActionCodec.fit(data.actions)
    assert codec.gain == pytest.approx(team.action_gain, rel=1e-6)
    obs = [o.reshape(-1, o.shape[2]) for o in data.obs]
    np.testing.assert_allclose(codec.decode(data.actions.reshape(-1, team.n_agents, 5)), team.probs(obs), atol=1e-6)
    np.testing.assert_allclose(codec.encode(team.probs(obs)), team.act(obs), atol=1e-6)


def test_normalisation_is_fitted_on_recon_data_and_travels_with_the_models(tiny):
    team, train, _, out = tiny
    models = load(out, team.team_id)
    for j, o in enumerate(train.obs):
        mean, std = fit_scale(o)
        d = o.shape[2]
        np.testing.assert_allclose(models.bc.mean[j, :d].numpy(), mean, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(models.bc.std[j, :d].numpy(), std, rtol=1e-6)
    x, delta, _ = transition_pairs(train, models.window)
    np.testing.assert_allclose(models.transition.in_mean.numpy(), fit_scale(x)[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(models.transition.out_std.numpy(), fit_scale(delta)[1], rtol=1e-5)


def test_attack_time_replica_equals_the_training_path_on_raw_observations(tiny):
    """The replica stepped through episodes as an attack steps it (raw observations, one step at a time)
    gives what the trained network gives on the training-time windows: one preprocessing, not two."""
    team, _, held, out = tiny
    models = load(out, team.team_id)
    wins, valid, _ = episode_windows(held.obs, models.window)
    m = models.m
    for t in range(held.length):
        live = models.probs(t, held.obs[m][:, t])
        offline = models.bc.probs([(m, wins[m][:, t], valid[m][:, t])])[0]
        np.testing.assert_allclose(live, offline, rtol=0, atol=1e-7)
    # the windows really are normalised inside the network: shifting the stored mean moves the answer
    models.bc.mean[m] += 1.0
    assert not np.allclose(models.bc.probs([(m, wins[m][:, -1], valid[m][:, -1])])[0], live, atol=1e-4)


def test_saved_models_are_two_whole_files_with_provenance(tiny, tmp_path):
    team, _, _, out = tiny
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "models.pt"]  # no temporary left
    man = json.loads((out / "manifest.json").read_text())
    assert {"versions", "created_at"} <= set(man) and load(out, team.team_id).manifest["sha256"] == man["sha256"]
    listed = tmp_path / "listed"
    listed.mkdir()
    (listed / "models.pt").write_bytes((out / "models.pt").read_bytes())
    (listed / "manifest.json").write_text("[]")
    with pytest.raises(BlackBoxLoadError, match="not a JSON object") as err:
        load(listed, team.team_id)
    assert str(listed / "manifest.json") in str(err.value) and "\n" not in str(err.value)


def test_models_made_for_another_team_are_refused_in_one_line(tiny, tmp_path):
    team, _, _, out = tiny
    with pytest.raises(BlackBoxLoadError, match="made for team") as err:
        load(out, "0" * 64)
    assert "\n" not in str(err.value)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "models.pt").write_bytes((out / "models.pt").read_bytes()[:-10] + b"0" * 10)
    (bad / "manifest.json").write_text((out / "manifest.json").read_text())
    with pytest.raises(BlackBoxLoadError, match="checksum"):
        load(bad, team.team_id)
    man = json.loads((out / "manifest.json").read_text())
    other = tmp_path / "other"
    other.mkdir()
    (other / "models.pt").write_bytes((out / "models.pt").read_bytes())
    (other / "manifest.json").write_text(json.dumps({**man, "team_id": "f" * 64}))
    res = subprocess.run(marlguard("generate", "--env", team.env, "--attack", "random", "--setting", "black",
                                   "--rate", "0.5", "--blackbox", str(other), "--episodes", "2",
                                   "--out", str(tmp_path / "x.parquet")), capture_output=True, text=True)
    assert res.returncode == 2 and "made for team" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_history_resets_at_step_zero_and_refuses_skipped_steps(tiny):
    team, _, held, out = tiny
    models = load(out, team.team_id)
    first = models.probs(0, held.obs[models.m][:, 0])
    models.probs(1, held.obs[models.m][:, 1])
    np.testing.assert_allclose(models.probs(0, held.obs[models.m][:, 0]), first)  # a new episode
    with pytest.raises(ValueError, match="every step"):
        models.probs(2, held.obs[models.m][:, 2])
    with pytest.raises(ValueError, match="worlds"):
        models.probs(1, held.obs[models.m][:3, 1])


def test_counterfactual_kl_is_zero_for_the_executed_action_and_positive_elsewhere(tiny):
    team, _, held, out = tiny
    models = load(out, team.team_id)
    b, m = held.episodes, models.m
    for t in range(3):
        obs = [o[:, t] for o in held.obs]
        executed = held.actions[:, t, m]
        cands = np.stack([executed, np.roll(executed, 1, axis=-1), np.eye(5, dtype=np.float32)[np.zeros(b, int)]])
        got = models.counterfactual_kl(t, obs, cands, executed=executed)
        assert got.shape == (3, b)
        np.testing.assert_allclose(got[0], 0.0, atol=1e-9)
        assert (got >= -1e-12).all() and (got[1:] > 0).any()
    assert models.teammates == tuple(j for j in range(team.n_agents) if j != m and team.spec.roles[j] == team.spec.roles[m])


def test_continuing_a_shared_prefix_equals_running_the_whole_window(tiny):
    team, _, held, out = tiny
    models = load(out, team.team_id)
    wins, valid, _ = episode_windows(held.obs, models.window)
    rng = np.random.default_rng(0)
    k, t, b = 3, 6, held.episodes
    for p_len in (3, 2, 0):
        batches, joined = [], []
        for j in range(team.n_agents):
            pw, pv = wins[j][:, t, models.window - p_len:], valid[j][:, t, models.window - p_len:]
            sw = rng.normal(size=(k * b, models.window - p_len, pw.shape[-1])).astype(np.float32)
            sv = np.ones((k * b, models.window - p_len), bool)
            batches.append((j, pw, pv, sw, sv))
            joined.append((j, np.concatenate([np.tile(pw, (k, 1, 1)), sw], 1), np.concatenate([np.tile(pv, (k, 1)), sv], 1)))
        for fast, full in zip(models.bc.probs_continued(batches, k), models.bc.probs(joined), strict=True):
            np.testing.assert_allclose(fast, full, atol=1e-6)


def test_recon_command_writes_team_checked_models_with_their_provenance(tmp_path):
    out = tmp_path / "bb"
    res = subprocess.run(marlguard("recon", "--env", "deception", "--episodes", "16", "--held-out", "4",
                                   "--bc-epochs", "1", "--transition-epochs", "1", "--out", str(out)),
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    man = json.loads((out / "manifest.json").read_text())
    team = load_shipped("deception")
    assert man["team_id"] == team.team_id and man["episodes"] == 16 and "recon" in man["command"]
    assert man["heldout"]["episodes"] == 4 and man["heldout"]["first_episode"] == 16
    load(out, team.team_id)
    bad = subprocess.run(marlguard("recon", "--env", "spread", "--team", str(tmp_path / "none"), "--out", str(out)),
                         capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
