"""`policy_check` reproduces the lab's white-box reference on the same steps (a consistency test, both
execution modes, both envs), blames only monitored agents, and refuses what does not belong together in one
line before any work; the reference table's bootstrap is the AUROC it says it is."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from marlguard.detector.models.policy_check import PolicyCheck
from marlguard.detector.models.policy_file import PolicyFileError
from marlguard.detector.windows import windows_of
from marlguard.generator.maddpg import export
from marlguard.generator.maddpg.team import load_shipped
from marlguard.streams.artifacts import sha256_bytes, write_bytes, write_json
from marlguard.streams.datasets.dataset import read_dataset
from marlguard.streams.errors import UsageError
from marlguard.streams.seeds import seed_range
from marlguard.tools.cli import main
from marlguard.tools.lab.evaluation.bootstrap import paired_auroc, weighted_auroc
from marlguard.tools.lab.evaluation.reference import reference_scores
from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

ATOL = 1e-5
CASES = [("spread", "sampled"), ("spread", "soft"), ("deception", "sampled"), ("deception", "soft")]


@pytest.fixture(scope="module")
def teams():
    return {env: load_shipped(env) for env in ("spread", "deception")}


@pytest.fixture(scope="module")
def policies(teams, tmp_path_factory):
    out = tmp_path_factory.mktemp("policies")
    for env, team in teams.items():
        export.export_policy(team, out / f"{env}.onnx")
    return {env: out / f"{env}.onnx" for env in teams}


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """Per case, 30 episodes of the random white-box attack at 25 % (training seeds: fit may read them)."""
    out, paths = tmp_path_factory.mktemp("data"), {}
    for k, (env, mode) in enumerate(CASES):
        paths[env, mode] = out / f"{env}-{mode}.parquet"
        generate_dataset(GenerateConfig(env=env, attack="random", rate=0.25, episodes=30, execution=mode,
                                        seed=seed_range("detector_train").start + 100 * k, out=paths[env, mode]))
    return paths


@pytest.mark.parametrize("env, mode", CASES)
def test_policy_check_reproduces_the_reference(env, mode, teams, policies, datasets):
    ds = read_dataset(datasets[env, mode])
    assert ds.execution == mode
    w = windows_of(ds)
    model = PolicyCheck(env=env, policy=str(policies[env]), execution=mode, team_id=teams[env].team_id)
    scores, blamed = model.fit(w.x[:5], w.mask[:5]).score_and_attribute(w.x, w.mask)
    ref = reference_scores(teams[env], ds)
    np.testing.assert_allclose(scores, ref.reference, atol=ATOL, rtol=0)
    monitored = np.array(ds.spec.good_agents)
    assert set(np.unique(blamed)) <= set(monitored) | {-1}  # deception's adversary is never blamed; a tie: nobody
    top = np.sort(ref.per_agent, axis=1)
    clear = top[:, -1] - top[:, -2] > 1e-4  # steps whose most anomalous agent is not a near-tie
    np.testing.assert_array_equal(blamed[clear], monitored[ref.per_agent[clear].argmax(axis=1)])
    # the attack leaves its trace: overridden steps score higher, the compromised agent's own score too
    assert roc_auc_score(w.y, scores) > 0.9
    own = ref.own(w.compromised)
    assert np.isfinite(own).all() and roc_auc_score(w.y, own) > 0.9


def test_clean_soft_steps_score_zero(teams, policies, tmp_path):
    path = tmp_path / "clean.parquet"
    generate_dataset(GenerateConfig(env="deception", attack="none", episodes=4, execution="soft", out=path))
    w = windows_of(read_dataset(path))
    model = PolicyCheck(env="deception", policy=str(policies["deception"]), execution="soft").fit(w.x, w.mask)
    assert model.score(w.x, w.mask).max() < 1e-5  # soft execution: the executed vector is the map of pi


def _one_line(err) -> str:
    text = str(err.value)
    assert "\n" not in text
    return text


def test_bad_policies_and_windows_are_refused_in_one_line(teams, policies, datasets, tmp_path):
    w = windows_of(read_dataset(datasets["deception", "sampled"]))
    x, mask = w.x[:4], w.mask[:4]
    with pytest.raises(PolicyFileError) as err:  # a sidecar naming another team
        PolicyCheck(env="deception", policy=str(policies["deception"]), team_id="0" * 64).fit(x, mask)
    assert "of team" in _one_line(err) and str(policies["deception"]) in _one_line(err)
    with pytest.raises(PolicyFileError) as err:  # another env
        PolicyCheck(env="deception", policy=str(policies["spread"])).fit(x, mask)
    assert "for env 'spread'" in _one_line(err)
    team = teams["deception"]  # a consistent graph + sidecar that exports one of the two good agents only
    data = export.policy_graph(team, (1,)).SerializeToString(deterministic=True)
    part = tmp_path / "part.onnx"
    write_bytes(part, data)
    write_json(part.with_suffix(".json"), export.sidecar(team, (1,), part.name, sha256_bytes(data), None))
    with pytest.raises(UsageError) as err:
        PolicyCheck(env="deception", policy=str(part)).fit(x, mask)
    assert "missing agent_1" in _one_line(err)
    with pytest.raises(UsageError) as err:  # windows without every agent's observations
        PolicyCheck(env="deception", policy=str(policies["deception"])).fit(x[..., :10], mask)
    assert "observation" in _one_line(err)
    with pytest.raises(UsageError) as err:
        PolicyCheck(env="deception", policy=str(tmp_path / "none.onnx")).fit(x, mask)
    assert "policy=" in _one_line(err)
    meta = json.loads(policies["deception"].with_suffix(".json").read_text())
    bad = tmp_path / "bad.onnx"  # a sidecar whose agents are not the env's
    write_bytes(bad, policies["deception"].read_bytes())
    write_json(bad.with_suffix(".json"), {**meta, "agents": [{**meta["agents"][0], "name": "agent_9"}]})
    with pytest.raises(PolicyFileError) as err:
        PolicyCheck(env="deception", policy=str(bad)).fit(x, mask)
    assert "agent_9" in _one_line(err)


def test_fit_and_score_a_policy_check_set(policies, datasets, tmp_path, capsys):
    clean = tmp_path / "clean.parquet"
    generate_dataset(GenerateConfig(env="deception", attack="none", episodes=20, execution="sampled", out=clean,
                                    seed=seed_range("detector_train").start + 1000))
    data, out = str(datasets["deception", "sampled"]), str(tmp_path / "set")
    code = main(["fit", "--env", "deception", "--data", data, "--models", "policy_check", "--policy",
                 str(policies["spread"]), "--out", out])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "spread" in err  # refused before any work
    assert not (tmp_path / "set").exists()
    assert main(["fit", "--env", "deception", "--data", data, "--models", "policy_check", "--out", out]) == 2
    assert "--policy" in capsys.readouterr().err
    assert main(["fit", "--env", "deception", "--data", data, str(clean), "--models", "policy_check", "--policy",
                 str(policies["deception"]), "--out", out]) == 0
    capsys.readouterr()
    assert main(["score", "--models", out, data]) == 0
    assert "policy_check" in capsys.readouterr().out


def test_weighted_auroc_is_the_auroc_and_the_bootstrap_is_paired():
    rng = np.random.default_rng(0)
    episode = np.repeat(np.arange(40), 25)
    y = rng.random(len(episode)) < 0.3
    a = np.round(rng.normal(size=len(y)) + y, 1)  # ties on purpose
    np.testing.assert_allclose(weighted_auroc(a, y, episode, np.ones((1, 40)))[0], roc_auc_score(y, a), atol=1e-12)
    ivs = paired_auroc({"R": a, "same": a.copy(), "noise": rng.normal(size=len(y))}, y, episode, "R", seed=1,
                       replicates=200)
    assert ivs["R"].low <= ivs["R"].auroc <= ivs["R"].high
    assert ivs["same"].diff == ivs["same"].diff_low == ivs["same"].diff_high == 0.0
    assert ivs["noise"].diff_high < 0 < ivs["noise"].high - 0.5 + 0.2
    again = paired_auroc({"R": a}, y, episode, "R", seed=1, replicates=200)["R"]
    assert (again.low, again.high) == (ivs["R"].low, ivs["R"].high)  # seeded


def test_any_graph_that_follows_the_sidecar_contract_works(datasets, tmp_path):
    """A third party's policy: one MatMul and a LogSoftmax per agent, named and described as the sidecar says."""
    from onnx import TensorProto, helper, numpy_helper

    from marlguard.streams.artifacts import POLICY_FILE_FORMAT
    from marlguard.streams.envspec import env_spec

    spec, rng = env_spec("spread"), np.random.default_rng(5)
    weights = {a: rng.normal(size=(spec.obs_sizes[i], 5)).astype(np.float32) for i, a in enumerate(spec.agents)}
    nodes, inits, inputs, outputs, agents = [], [], [], [], []
    for i, a in enumerate(spec.agents):
        inits.append(numpy_helper.from_array(weights[a], f"w_{a}"))
        nodes += [helper.make_node("MatMul", [f"in_{a}", f"w_{a}"], [f"z_{a}"]),
                  helper.make_node("LogSoftmax", [f"z_{a}"], [f"out_{a}"], axis=-1)]
        inputs.append(helper.make_tensor_value_info(f"in_{a}", TensorProto.FLOAT, ["n", spec.obs_sizes[i]]))
        outputs.append(helper.make_tensor_value_info(f"out_{a}", TensorProto.FLOAT, ["n", 5]))
        agents.append({"name": a, "index": i, "role": "good", "obs_size": spec.obs_sizes[i], "input": f"in_{a}",
                       "output": f"out_{a}"})
    graph = helper.make_model(helper.make_graph(nodes, "theirs", inputs, outputs, initializer=inits),
                              opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    data = graph.SerializeToString()
    path = tmp_path / "theirs.onnx"
    write_bytes(path, data)
    write_json(path.with_suffix(".json"), {"format": POLICY_FILE_FORMAT, "env": "spread", "agents": agents,
                                           "temperature": 1.0, "execution": {"action_gain": 1.0},
                                           "onnx_sha256": sha256_bytes(data), "team_id": "f" * 64})
    w = windows_of(read_dataset(datasets["spread", "sampled"]))
    scores = PolicyCheck(env="spread", policy=str(path), team_id="f" * 64).fit(w.x, w.mask).score(w.x, w.mask)
    offsets = np.cumsum([0, *spec.obs_sizes])
    last, worst = w.x[:, -1], np.zeros(len(w.x))
    for i, a in enumerate(spec.agents):
        z = last[:, offsets[i]:offsets[i + 1]].astype(np.float64) @ weights[a]
        pi = np.exp(z - z.max(axis=1, keepdims=True))
        pi /= pi.sum(axis=1, keepdims=True)
        k = last[:, offsets[-1] + 5 * i:offsets[-1] + 5 * i + 5].argmax(axis=1)
        u = (pi * (pi <= pi[np.arange(len(k)), k][:, None])).sum(axis=1)
        worst = np.maximum(worst, -np.log(u))
    np.testing.assert_allclose(scores, np.maximum(worst, 0.0), atol=ATOL, rtol=0)
