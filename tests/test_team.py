"""Shipped MADDPG teams: they load, play as their manifests say, and bad checkpoints fail clearly."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from marlguard.generator.maddpg.team import (
    TeamLoadError,
    load_shipped,
    load_team,
    sha256_file,
    shipped_team_dir,
)
from marlguard.generator.rollout import evaluate as ev
from marlguard.streams.envspec import env_spec

ENVS = ("spread", "deception")
N_CHECK = 50


@pytest.mark.parametrize("env", ENVS)
def test_shipped_team_matches_manifest(env):
    team = load_shipped(env)
    man = team.manifest
    assert team.env == env and team.team_id == man["sha256"] == sha256_file(shipped_team_dir(env) / "team.pt")
    assert tuple(man["obs_sizes"]) == env_spec(env).obs_sizes and team.execution == man["execution"]
    assert (shipped_team_dir(env) / "team.pt").stat().st_size < 500_000
    m = ev.evaluate(team.act, env, N_CHECK, "team_evaluation", execution="soft")  # the manifest's figures are soft
    # the first 50 evaluation episodes are replayed exactly ...
    for k, v in man["metrics_first50"].items():
        assert m[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k
    # ... and are near the 1000-episode figures
    full = man["metrics"]
    if env == "spread":
        assert abs(m["occupied_landmarks"] - full["occupied_landmarks"]) < 0.25
    else:
        assert abs(m["coop_dist"] - full["coop_dist"]) < 0.08


@pytest.mark.parametrize("env", ENVS)
def test_team_api(env):
    team = load_shipped(env)
    spec = env_spec(env)
    rng = np.random.default_rng(0)
    obs = [rng.normal(size=(7, d)).astype(np.float32) for d in spec.obs_sizes]
    p, a = team.probs(obs), team.act(obs)
    assert p.shape == a.shape == (7, spec.n_agents, 5) and p.dtype == np.float64 and a.dtype == np.float32
    np.testing.assert_allclose(p.sum(-1), 1.0, atol=1e-12)
    assert a.min() >= 0.0 and a.max() <= 1.0
    np.testing.assert_array_equal(a, team.act(obs))  # deterministic
    with pytest.raises(ValueError, match="observation"):
        team.probs([o[:, :-1] for o in obs])


def _copy(env, tmp_path):
    d = tmp_path / env
    shutil.copytree(shipped_team_dir(env), d)
    return d


def _one_line(err) -> str:
    msg = str(err.value)
    assert "\n" not in msg and msg
    return msg


def test_bad_checksum(tmp_path):
    d = _copy("spread", tmp_path)
    man = json.loads((d / "manifest.json").read_text())
    man["sha256"] = "0" * 64
    (d / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(TeamLoadError) as err:
        load_team(d)
    assert "checksum" in _one_line(err)


def test_tampered_checkpoint(tmp_path):
    d = _copy("deception", tmp_path)
    with open(d / "team.pt", "ab") as f:
        f.write(b"x")
    with pytest.raises(ValueError) as err:
        load_team(d / "team.pt")
    assert "checksum" in _one_line(err)


def test_wrong_env(tmp_path):
    with pytest.raises(TeamLoadError) as err:
        load_team(shipped_team_dir("spread"), env="deception")
    assert "'spread'" in _one_line(err) and "'deception'" in str(err.value)


def test_wrong_obs_sizes(tmp_path):
    d = _copy("spread", tmp_path)
    payload = torch.load(d / "team.pt", weights_only=True)
    payload["obs_sizes"] = [17, 17, 17]
    torch.save(payload, d / "team.pt")
    man = json.loads((d / "manifest.json").read_text())
    man["sha256"], man["obs_sizes"] = sha256_file(d / "team.pt"), [17, 17, 17]
    (d / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(TeamLoadError) as err:
        load_team(d)
    assert "observation sizes" in _one_line(err)


def test_missing_files(tmp_path):
    with pytest.raises(TeamLoadError) as err:
        load_team(tmp_path / "nowhere")
    assert "not found" in _one_line(err)
    d = _copy("spread", tmp_path)
    (d / "manifest.json").unlink()
    with pytest.raises(TeamLoadError) as err:
        load_team(d)
    assert "manifest not found" in _one_line(err)


def test_saving_writes_what_torch_writes_with_provenance_and_nothing_else(tmp_path):
    """The team id is the sha256 of team.pt, so the atomic write must not change a byte of it."""
    team = load_shipped("deception")
    direct = tmp_path / "direct"
    direct.mkdir()
    torch.save(team.payload(), direct / "team.pt")
    pt = team.save(tmp_path / "saved", {"command": "test"})
    assert pt.read_bytes() == (direct / "team.pt").read_bytes() and team.team_id == sha256_file(pt)
    assert sorted(p.name for p in pt.parent.iterdir()) == ["manifest.json", "team.pt"]
    man = load_team(pt.parent, env="deception").manifest
    assert man["command"] == "test" and man["sha256"] == team.team_id and {"versions", "created_at"} <= set(man)


def test_a_manifest_that_is_not_an_object(tmp_path):
    d = _copy("spread", tmp_path)
    (d / "manifest.json").write_text("[1, 2]")
    with pytest.raises(TeamLoadError) as err:
        load_team(d)
    assert "not a JSON object" in _one_line(err)


@pytest.mark.slow  # 30 s of MADDPG training
def test_short_training_beats_random(tmp_path):
    """A ~20 s seeded spread run already plays far better than uniform random actions."""
    from marlguard.generator.maddpg.train import TrainConfig, train

    cfg = TrainConfig(env="spread", episodes=3072, seed=3, warmup_episodes=512, eval_every=1536,
                      eval_episodes=200, final_eval_episodes=200)
    man = train(cfg, tmp_path / "run", progress=False)
    rnd = ev.evaluate(ev.random_policy("spread"), "spread", 200)
    assert man["metrics"]["team_return"] > rnd["team_return"] + 5  # about -15 against -25
    assert man["metrics"]["occupied_landmarks"] > 2 * rnd["occupied_landmarks"] + 0.05
    team = load_team(tmp_path / "run", env="spread")
    assert team.team_id == man["sha256"] and man["updates_run"] > 0
