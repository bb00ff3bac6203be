"""The owner's shipped model set: ``policy_check`` on the team's exported policy, OUT/owner/<mode>/<env>.

A defender who owns the team holds its policy, so its detector is the conditional p-value of each executed
action under pi (detector/models/policy_check.py): nothing is learnt, the threshold is set on the same clean
validation episodes as the default set's, and the sequential detector's drift on the same held-out attacked
training episodes. The set carries the policy it reads: ``policy/policy.onnx`` and its sidecar
``policy/policy.json`` exactly as `marlguard export-policy` writes them (the model's own folder embeds the
same graph bytes; the manifest's checksums cover both), so `marlguard fit --policy` and any ONNX runtime can
use the shipped file, and the model's ``policy`` parameter names it relative to the set's folder.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

from marlguard.streams.artifacts import sha256_file

logger = logging.getLogger(__name__)

POLICY_FILE = Path("policy") / "policy.onnx"  # in the set's folder; its sidecar is policy/policy.json


def build_owner(env: str, cfg, data: Path) -> Path:
    """Generates (or reuses) the training and validation datasets of ``env`` in ``data``, exports the shipped
    team's policy, fits the owner's set into OUT/owner/<mode>/<env>; returns that folder."""
    from marlguard.detector.modelsets.training import FitConfig, fit_model_set
    from marlguard.generator.maddpg.export import export_policy
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.streams.datasets.dataset import read_dataset
    from marlguard.tools.lab.ship_model_sets import describe, generate_runs, replace_folder, training_runs

    out = Path(cfg.out) / "owner" / cfg.execution / env
    runs = training_runs(env, cfg.episodes, cfg.clean_episodes())  # the default set's data: generated once
    paths = generate_runs(env, runs, data, cfg.execution)
    stage = out.with_name(out.name + ".partial")
    shutil.rmtree(stage, ignore_errors=True)
    team = load_shipped(env)
    export_policy(team, stage / POLICY_FILE, command=f"marlguard export-policy --env {env} --out policy.onnx")
    fit_cfg = FitConfig(models=("policy_check",), primary="policy_check", policy=str(stage / POLICY_FILE),
                        extra={"policy": {"file": str(POLICY_FILE), "sha256": sha256_file(stage / POLICY_FILE),
                                          "team_id": team.team_id}})
    train = [read_dataset(p) for name, p in paths.items() if name != "validation"]
    ms = fit_model_set(train, read_dataset(paths["validation"]), fit_cfg)
    ms.models["policy_check"].policy = str(POLICY_FILE)  # relative to the set: the path above was the stage's
    ms.save(stage)
    replace_folder(stage, out)
    describe(out, env, cfg, runs, {}, sets="owner")
    logger.info("owner's model set %s for %s team %s -> %s", ms.id, env, ms.team_id[:12], out)
    return out
