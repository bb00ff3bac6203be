"""The shipped detector model sets are keyed by execution mode, and every command picks the set of the mode of
its data: score (the dataset's recorded mode), evaluate (--execution), detect and record (--execution, until
begin records carry the mode), demo (its generators' mode); a --models set of the other mode is refused in one
line. Fast: the shipped sets, a few episodes, one tiny fit."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from marlguard.detector.modelsets.model_set import load_model_set
from marlguard.detector.modelsets.shipped import SHIPPED_EXECUTIONS, shipped_model_set_dir
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, EXECUTIONS
from marlguard.streams.errors import UsageError

ENVS = ("spread", "deception")
SET_BUDGET = 5 * 1024 * 1024  # bytes a shipped set may take (issue 14's size budget)


def _team_id(env: str) -> str:
    from marlguard.generator.maddpg.team import load_shipped

    return load_shipped(env).team_id


def test_a_set_is_shipped_for_every_mode_and_env_and_records_its_mode():
    assert SHIPPED_EXECUTIONS == EXECUTIONS  # the detector's copy of the generator's modes
    for env in ENVS:
        team = _team_id(env)
        for mode in EXECUTIONS:
            folder = shipped_model_set_dir(env, mode)
            assert folder.parts[-2:] == (mode, env)
            ms = load_model_set(folder)
            assert (ms.execution, ms.env, ms.team_id) == (mode, env, team)
            assert not ms.check_stream(env, team, mode)
            assert sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) <= SET_BUDGET


def test_an_unknown_mode_has_no_shipped_set():
    with pytest.raises(UsageError, match="no shipped model sets for 'greedy' execution"):
        shipped_model_set_dir("spread", "greedy")


def _detect_args(execution: str, models=None) -> argparse.Namespace:
    return argparse.Namespace(env="spread", models=models, only=None, execution=execution)


def test_detect_picks_the_set_of_its_execution_and_refuses_the_other():
    from marlguard.tools.cli import build_parser
    from marlguard.tools.commands.detect import load_models, recorder_args
    from marlguard.tools.commands.execution_flag import stream_execution_default

    assert stream_execution_default() == DEFAULT_EXECUTION
    for command in ("detect", "record"):
        extra = ["--rerun-dir", "r"] if command == "record" else []
        assert build_parser().parse_args([command, *extra]).execution == DEFAULT_EXECUTION
    for mode in EXECUTIONS:
        assert load_models(_detect_args(mode)).execution == mode
    soft, sampled = (str(shipped_model_set_dir("spread", m)) for m in ("soft", "sampled"))
    with pytest.raises(UsageError, match=r"fitted on sampled execution, the data is soft") as err:
        load_models(_detect_args("soft", sampled))
    assert str(err.value).startswith(sampled) and "\n" not in str(err.value)
    with pytest.raises(UsageError, match=r"fitted on soft execution, the data is sampled"):
        load_models(_detect_args("sampled", soft))
    args = build_parser().parse_args(["detect", "--execution", "sampled", "--rerun-dir", "r"])
    rec = recorder_args(args, "w0of1")
    assert rec[rec.index("--execution") + 1] == "sampled"  # the recorder loads the detector's set


def test_evaluate_refuses_a_set_of_the_other_mode_before_any_work(tmp_path):
    from marlguard.tools.lab.evaluation.protocol import EvaluationConfig, evaluate

    soft = shipped_model_set_dir("spread", "soft")
    cfg = EvaluationConfig(env="spread", models=str(soft), execution="sampled", episodes=5, keep_data=tmp_path)
    with pytest.raises(UsageError, match="fitted on soft execution, the data is sampled"):
        evaluate(cfg, progress=False)
    assert not any(tmp_path.iterdir())


def test_score_picks_the_shipped_set_of_the_datasets_mode_and_refuses_the_other(tmp_path, capsys):
    from marlguard.tools.cli import main
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    data = tmp_path / "sampled"
    generate_dataset(GenerateConfig(env="spread", episodes=4, execution="sampled", out=data))
    out = tmp_path / "scores.parquet"
    assert main(["score", str(data), "--out", str(out)]) == 0
    used = pq.read_schema(out).metadata[b"marlguard.model_set"].decode()
    assert used == load_model_set(shipped_model_set_dir("spread", "sampled")).id
    capsys.readouterr()
    soft = str(shipped_model_set_dir("spread", "soft"))
    assert main(["score", str(data), "--models", soft, "--out", str(tmp_path / "no.parquet")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "fitted on soft execution, the data is sampled (--force" in err, err
    assert not (tmp_path / "no.parquet").exists()


def test_ship_model_sets_writes_the_sets_of_a_mode_under_their_folders(tmp_path):
    from marlguard.detector.modelsets.budget import ModelBudget
    from marlguard.tools.lab.ship_model_sets import ShipConfig, held_out_families, ship_model_sets

    budgets = {"likelihood": ModelBudget(epochs=1, clean_episodes=16), "dense": ModelBudget(epochs=2)}
    cfg = ShipConfig(envs=("spread",), epochs=1, episodes=12, out=tmp_path, execution="sampled",
                     models=("dense", "likelihood"), budgets=budgets, choice=(("timed", "white", 0.25),),
                     choice_episodes=6)
    default, owner = ship_model_sets(cfg)
    assert default == tmp_path / "sampled" / "spread" and owner == tmp_path / "owner" / "sampled" / "spread"
    manifest = json.loads((default / "manifest.json").read_text())
    assert manifest["execution"] == "sampled" and "--execution sampled" in manifest["made_by"]
    assert all("sampled execution" in line for line in manifest["train"])
    assert "clean: 16 clean episodes" in manifest["train"][0]  # the likelihood's budget asked for more
    assert manifest["budgets"]["likelihood"] == {"epochs": 1, "clean_episodes": 16, "params": {}}
    assert manifest["budgets"]["dense"]["clean_episodes"] == 12  # the others keep the common budget
    assert json.loads((default / "dense" / "model.json").read_text())["params"]["epochs"] == 2
    choice = manifest["primary_choice"]
    assert manifest["primary"] == choice["chosen"] == max(choice["auroc"], key=choice["auroc"].get)
    assert "timed" in manifest["held_out_families"] and "random" not in held_out_families()
    ms = load_model_set(owner)
    assert list(ms.models) == ["policy_check"] and ms.primary == "policy_check"
    assert ms.models["policy_check"].policy == "policy/policy.onnx" and (owner / "policy" / "policy.json").is_file()


def test_a_set_merged_from_parts_fitted_apart_holds_them_all_and_chooses_its_primary(tmp_path):
    from marlguard.tools.lab.ship_model_sets import ShipConfig, ship_model_sets

    def part(name, models, **kw):
        cfg = ShipConfig(envs=("spread",), epochs=1, episodes=12, out=tmp_path / name, execution="sampled",
                         models=models, budgets={}, sets=("default",), data=tmp_path / "data", **kw)
        return ship_model_sets(cfg)[0]

    part("a", ("dense",), choice=())
    part("b", ("online_linear", "predictive_lstm"), choice=())
    (merged,) = ship_model_sets(ShipConfig(envs=("spread",), epochs=1, episodes=12, out=tmp_path / "m",
                                           execution="sampled", models=("dense", "online_linear", "predictive_lstm"),
                                           budgets={}, sets=("default",), data=tmp_path / "data",
                                           choice=(("timed", "white", 0.25),), choice_episodes=6,
                                           merge=(tmp_path / "a", tmp_path / "b")))
    ms = load_model_set(merged)
    manifest = json.loads((merged / "manifest.json").read_text())
    assert sorted(ms.models) == ["dense", "online_linear", "predictive_lstm"]
    assert ms.primary == manifest["primary_choice"]["chosen"] and ms.sequential.base == "predictive_lstm"
    assert [p["models"] for p in manifest["parts"]] == [["dense"], ["online_linear", "predictive_lstm"]]
    with pytest.raises(UsageError, match="dense is in both"):
        ship_model_sets(ShipConfig(envs=("spread",), episodes=12, out=tmp_path / "n", execution="sampled",
                                   sets=("default",), data=tmp_path / "data", choice=(),
                                   merge=(tmp_path / "a", tmp_path / "a")))


def test_a_budget_that_no_fit_can_honour_is_refused_in_one_line():
    from marlguard.detector.modelsets.budget import ModelBudget

    with pytest.raises(UsageError, match="budget of knn: clean_episodes must be a positive integer"):
        ModelBudget(clean_episodes=0).check("knn")
    with pytest.raises(UsageError, match="budget of knn: seed are set by the fit"):
        ModelBudget(params={"seed": 3}).check("knn")


PAPER_MODELS = {"dense", "binary_lstm", "random_forest", "svm", "knn", "predictive_lstm", "ensemble"}


@pytest.mark.parametrize("env", ENVS)
def test_the_default_sampled_set_holds_every_model_and_records_its_primary_choice(env):
    """Issue 14's default set: every model of the paper, the black-box likelihood and river's online models,
    the primary chosen on validation episodes of attack families no supervised model trained on."""
    manifest = json.loads((shipped_model_set_dir(env, "sampled") / "manifest.json").read_text())
    assert PAPER_MODELS | {"likelihood", "online_hst", "online_linear"} <= set(manifest["models"])
    choice = manifest["primary_choice"]
    assert manifest["primary"] == choice["chosen"] == max(choice["auroc"], key=choice["auroc"].get)
    families = {line.split(": ")[1].split()[1] for line in choice["data"]}  # "<name>: N <attack> ..."
    assert families and families <= set(manifest["held_out_families"])
    assert {"timed", "counterfactual", "stealthy", "matched", "adversarial", "planned"} <= set(manifest["held_out_families"])
    assert all("random" in line or "clean" in line for line in manifest["train"])  # nothing else trained on
    assert set(manifest["budgets"]) == set(manifest["models"])


def _owner_cases():
    return [(env, mode) for env in ENVS for mode in SHIPPED_EXECUTIONS
            if (shipped_model_set_dir(env, mode, owner=True) / "manifest.json").is_file()]


def test_an_owner_set_is_shipped_for_every_env_under_sampled_execution():
    assert {env for env, mode in _owner_cases() if mode == "sampled"} == set(ENVS)


@pytest.mark.parametrize("env, mode", _owner_cases())
def test_the_owner_set_loads_and_reproduces_the_reference(env, mode, tmp_path):
    """The shipped owner's set: policy_check on the policy file it carries (checksummed, the team's), scoring
    what the lab's white-box reference scores to 1e-5 on a few test episodes."""
    from marlguard.detector.windows import windows_of
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.streams.artifacts import sha256_file
    from marlguard.streams.datasets.dataset import read_dataset
    from marlguard.streams.seeds import seed_range
    from marlguard.tools.lab.evaluation.reference import reference_scores
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    folder = shipped_model_set_dir(env, mode, owner=True)
    ms = load_model_set(folder)
    team = load_shipped(env)
    assert (ms.env, ms.team_id, ms.execution, list(ms.models), ms.primary) == (env, team.team_id, mode,
                                                                                ["policy_check"], "policy_check")
    policy = json.loads((folder / "manifest.json").read_text())["policy"]
    assert sha256_file(folder / policy["file"]) == policy["sha256"] and policy["team_id"] == team.team_id
    assert sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) <= SET_BUDGET
    data = tmp_path / "d"
    generate_dataset(GenerateConfig(env=env, attack="random", rate=0.25, episodes=6, execution=mode,
                                    seed=seed_range("detector_test/tests").start + 1400, out=data))
    ds = read_dataset(data)
    w = windows_of(ds)
    scores, blamed = ms.score_all(w.x, w.mask)
    np.testing.assert_allclose(scores["policy_check"], reference_scores(team, ds).reference, atol=1e-5, rtol=0)
    assert set(np.unique(blamed)) <= set(ds.spec.good_agents) | {-1}  # a monitored agent, or nobody on a tie


def test_models_owner_names_the_shipped_owner_set(tmp_path):
    from marlguard.detector.modelsets.shipped import model_set_dir
    from marlguard.tools.commands.detect import load_models

    assert model_set_dir("owner", "spread", "sampled") == shipped_model_set_dir("spread", "sampled", owner=True)
    assert model_set_dir(None, "spread", "sampled") == shipped_model_set_dir("spread", "sampled")
    assert model_set_dir(str(tmp_path), "spread", "sampled") == tmp_path
    assert list(load_models(_detect_args("sampled", "owner")).models) == ["policy_check"]


SHIPPED_BUDGET = 25 * 1024 * 1024  # bytes of every shipped artifact together (issue 14)


def test_everything_shipped_fits_the_total_budget():
    from marlguard.detector.modelsets.shipped import MODEL_SETS_DIR

    generator = MODEL_SETS_DIR.parent.parent / "generator"
    folders = [MODEL_SETS_DIR] + [generator / name for name in ("teams", "blackbox_models", "adversary_policies",
                                                                 "attacks/calibrations")]
    assert all(f.is_dir() for f in folders)
    total = sum(p.stat().st_size for f in folders for p in f.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    assert total <= SHIPPED_BUDGET, f"{total / 2**20:.1f} MiB shipped"


def test_intervals_resample_episodes_and_bracket_the_point_value():
    from marlguard.tools.lab.evaluation.intervals import bootstrap_rate, bootstrap_steps, wilson

    lo, hi = wilson(0, 10)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.2775, abs=1e-4)
    assert wilson(5, 10)[0] == pytest.approx(1 - wilson(5, 10)[1])
    rng = np.random.default_rng(1)
    episode = np.repeat(np.arange(40), 25)
    y = rng.random(len(episode)) < 0.25
    s = y + rng.normal(0, 0.7, len(y))
    m = bootstrap_steps(s, s > 0.8, y, episode, 50, np.random.default_rng(0))
    for name in ("auroc", "precision", "recall"):
        assert m[name]["ci95"][0] <= m[name]["value"] <= m[name]["ci95"][1], name
    same = bootstrap_steps(s, s > 0.8, y, episode, 50, np.random.default_rng(0))
    assert same == m  # a fixed seed, the same intervals
    fpr = bootstrap_rate(s > 0.8, episode, 50, np.random.default_rng(0))
    assert fpr["ci95"][0] <= fpr["value"] <= fpr["ci95"][1]
