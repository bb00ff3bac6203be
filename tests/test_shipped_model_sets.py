"""The shipped detector model sets are keyed by execution mode, and every command picks the set of the mode of
its data: score (the dataset's recorded mode), evaluate (--execution), detect and record (--execution, until
begin records carry the mode), demo (its generators' mode); a --models set of the other mode is refused in one
line. Fast: the shipped sets, a few episodes, one tiny fit."""

from __future__ import annotations

import argparse
import json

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


def test_ship_model_sets_writes_the_set_of_a_mode_under_its_folder(tmp_path):
    from marlguard.tools.lab.ship_model_sets import ShipConfig, ship_model_sets

    [folder] = ship_model_sets(ShipConfig(envs=("spread",), epochs=1, episodes=12, out=tmp_path,
                                          execution="sampled"))
    assert folder == tmp_path / "sampled" / "spread"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["execution"] == "sampled" and "--execution sampled" in manifest["made_by"]
    assert all("sampled execution" in line for line in manifest["train"])


def test_intervals_resample_episodes_and_bracket_the_point_value():
    import numpy as np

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
