"""`marlguard export-policy`: the ONNX graph equals the torch actors, and the detector's loader refuses what
does not belong together, in one line."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from marlguard.detector.models import policy_file
from marlguard.detector.models.policy_file import PolicyFileError, load_policy_file
from marlguard.generator.envs.backends import make_batch
from marlguard.generator.maddpg import export
from marlguard.generator.maddpg.nets import Actor
from marlguard.generator.maddpg.team import Team, load_shipped, load_team
from marlguard.streams.errors import UsageError
from marlguard.tools.cli import main

ATOL = 1e-5


def reference_log_pi(team: Team, obs) -> np.ndarray:
    """log pi = log_softmax(mu(o) / T) of every agent from the torch actors (float64 after the network)."""
    z = torch.from_numpy(team.logits(obs).astype(np.float64)) / team.temperature
    return torch.log_softmax(z, dim=-1).numpy()


def real_observations(team: Team, steps: int = 12, worlds: int = 4) -> list[np.ndarray]:
    """Observations of the team playing clean on the twin, stacked over steps and worlds."""
    batch = make_batch("twin", team.env, np.arange(worlds) + 7000, 25)
    seen = [[o] for o in batch.obs]
    for _ in range(steps):
        batch.step(team.act(batch.obs))
        for i, o in enumerate(batch.obs):
            seen[i].append(o)
    batch.close()
    return [np.concatenate(s).astype(np.float32) for s in seen]


def random_observations(team: Team, n: int = 64) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [(2.0 * rng.normal(size=(n, d))).astype(np.float32) for d in team.obs_sizes]


def assert_matches(team: Team, policy, obs) -> None:
    ref = reference_log_pi(team, obs)[:, [a.index for a in policy.agents]]
    got = policy.log_pi(obs)
    assert got.shape == ref.shape and got.dtype == np.float32
    np.testing.assert_allclose(got, ref, atol=ATOL, rtol=0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Both shipped teams exported: spread (good agents), deception (good agents, and with its adversary)."""
    out = tmp_path_factory.mktemp("policies")
    files = {}
    for env, adversary in (("spread", False), ("deception", False), ("deception", True)):
        path = out / f"{env}{'-adv' if adversary else ''}.onnx"
        export.export_policy(load_shipped(env), path, with_adversary=adversary)
        files[env, adversary] = path
    return files


@pytest.mark.parametrize("env, adversary", [("spread", False), ("deception", False), ("deception", True)])
def test_graph_matches_the_torch_actors(exported, env, adversary):
    team = load_shipped(env)
    policy = load_policy_file(exported[env, adversary], team_id=team.team_id, env=env)
    expected = {"spread": ("agent_0", "agent_1", "agent_2"), "deception": ("agent_0", "agent_1")}[env]
    assert policy.names == (("adversary_0",) if adversary else ()) + expected
    for obs in (random_observations(team), real_observations(team)):
        assert_matches(team, policy, obs)
    obs = real_observations(team, steps=2, worlds=2)
    np.testing.assert_allclose(policy.executed(obs), team.act(obs)[:, [a.index for a in policy.agents]], atol=ATOL)
    by_name = {team.spec.agents[i]: o for i, o in enumerate(obs)}  # a mapping by name gives the same
    np.testing.assert_array_equal(policy.log_pi(by_name), policy.log_pi(obs))
    assert policy.log_pi([o[:1] for o in obs]).shape == (1, len(policy.agents), 5)  # batch is dynamic


def test_sidecar_says_what_the_graph_holds(exported):
    meta = json.loads(exported["deception", True].with_suffix(".json").read_text())
    team = load_shipped("deception")
    assert meta["format"] == export.FORMAT == policy_file.FORMAT and meta["team_id"] == team.team_id
    assert meta["primitives"] == ["no-op", "-x", "+x", "-y", "+y"] and meta["opset"] == export.OPSET
    assert meta["execution"] == {"mode": "gain", "action_gain": 2.0, "executed": "min(1, action_gain * pi)"}
    assert [(a["name"], a["index"], a["role"], a["obs_size"]) for a in meta["agents"]] == [
        ("adversary_0", 0, "adversary", 8), ("agent_0", 1, "good", 10), ("agent_1", 2, "good", 10)]
    assert meta["exporter"]["name"] == "onnx.helper" and meta["onnx_file"] == "deception-adv.onnx"


def test_shared_actor_with_agent_ids_temperature_and_gain(tmp_path):
    torch.manual_seed(0)
    team = Team("spread", [((0, 1, 2), Actor(18, n_ids=3))], temperature=0.7, action_gain=2.0)
    team.save(tmp_path / "team")
    team = load_team(tmp_path / "team", env="spread")
    export.export_policy(team, tmp_path / "p.onnx")
    policy = load_policy_file(tmp_path / "p.onnx")
    for obs in (random_observations(team), real_observations(team, steps=3)):
        assert_matches(team, policy, obs)
    np.testing.assert_allclose(policy.executed(obs), team.act(obs), atol=ATOL)


def test_export_is_deterministic(exported, tmp_path):
    again = tmp_path / "again.onnx"
    export.export_policy(load_shipped("spread"), again)
    assert again.read_bytes() == exported["spread", False].read_bytes()


def _one_line_refusal(path, match: str, named=None, **kw) -> str:
    """The loader's refusal: one line that names the file at fault (the graph unless ``named``)."""
    with pytest.raises(PolicyFileError, match=match) as err:
        load_policy_file(path, **kw)
    msg = str(err.value)
    assert "\n" not in msg and str(named or path) in msg
    return msg


def test_tampered_graph_and_foreign_sidecar_are_refused(exported, tmp_path):
    src = exported["deception", False]
    tampered = tmp_path / "tampered.onnx"
    data = bytearray(src.read_bytes())
    data[-8] ^= 0x01  # one bit of a weight
    tampered.write_bytes(bytes(data))
    shutil.copy(src.with_suffix(".json"), tampered.with_suffix(".json"))
    _one_line_refusal(tampered, "checksum mismatch for .*tampered.onnx")
    # the graph of one team beside the sidecar of another
    mixed = tmp_path / "mixed.onnx"
    shutil.copy(src, mixed)
    shutil.copy(exported["spread", False].with_suffix(".json"), mixed.with_suffix(".json"))
    _one_line_refusal(mixed, "checksum mismatch for .*mixed.onnx")
    # a file of another team than the caller expects
    _one_line_refusal(src, "is of team", team_id=load_shipped("spread").team_id)
    _one_line_refusal(src, "is for env 'deception', not 'spread'", env="spread")


def test_missing_or_malformed_sidecar_is_refused(exported, tmp_path):
    path = tmp_path / "p.onnx"
    shutil.copy(exported["spread", False], path)
    side = path.with_suffix(".json")
    _one_line_refusal(path, "policy sidecar not found", named=side)
    side.write_text("{not json")
    _one_line_refusal(path, "unreadable policy sidecar", named=side)
    meta = json.loads(exported["spread", False].with_suffix(".json").read_text())
    for broken in ({**meta, "format": "other/1"}, {k: v for k, v in meta.items() if k != "onnx_sha256"},
                   {**meta, "agents": [{**meta["agents"][0], "obs_size": 10}]}):
        side.write_text(json.dumps(broken))
        _one_line_refusal(path, "malformed policy sidecar", named=side)


def test_bad_inputs_are_user_errors(exported):
    team = load_shipped("spread")
    policy = load_policy_file(exported["spread", False])
    with pytest.raises(UsageError, match="expected"):
        policy.log_pi([o[:, :-1] for o in random_observations(team)])
    with pytest.raises(UsageError, match="no adversary"):
        export.export_policy(team, "unused.onnx", with_adversary=True)
    with pytest.raises(UsageError, match="must end in .onnx"):
        export.export_policy(team, "policy.bin")


def test_command_writes_a_loadable_pair(tmp_path, capsys):
    out = tmp_path / "deception.onnx"
    assert main(["export-policy", "--env", "deception", "--with-adversary", "--out", str(out)]) == 0
    assert "written to" in capsys.readouterr().out
    assert load_policy_file(out).names == ("adversary_0", "agent_0", "agent_1")
    assert main(["export-policy", "--out", str(out)]) == 2  # no team named


def test_help_and_the_loader_import_no_torch(exported):
    """`export-policy --help` builds no torch; a defender loads and runs the policy without torch or generator."""
    code = ("import sys\nfrom marlguard.tools.cli import main\ntry:\n    main(['export-policy', '--help'])\n"
            "except SystemExit:\n    pass\nprint(sorted(m for m in ('torch', 'sklearn') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip().endswith("[]"), res.stdout + res.stderr
    code = ("import sys, numpy as np\nfrom marlguard.detector.models.policy_file import load_policy_file\n"
            f"p = load_policy_file({str(exported['spread', False])!r})\n"
            "print(p.log_pi([np.zeros((2, 18), np.float32)] * 3).shape, "
            "sorted(m for m in sys.modules if m == 'torch' or m.startswith('marlguard.generator')))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "(2, 3, 5) []", res.stdout + res.stderr
