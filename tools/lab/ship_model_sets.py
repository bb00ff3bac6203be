"""Rebuilding the shipped detector model sets from the shipped teams (a maintainer's job), in-process.

For each environment, under one execution mode (generator/rollout/execution.py: every dataset is generated
under it and the set records it): ``episodes`` clean training episodes (8,800 = 220,000 steps, the paper's
size) and as many randomly-timed white-box 50 % episodes from the detector_train seed range (the compromised
agent each good agent in turn), max(200, episodes / 4) clean validation episodes from detector_validation
(thresholds at 1 % false positives), then the default set fitted into OUT/<mode>/<env>. The datasets go to a
temporary folder: they are regenerated, never committed. OUT defaults to out/model_sets under the working directory; the
shipped sets (detector/model_sets) change only when that folder is named (`make refresh-shipped`).
"""

from __future__ import annotations

import json
import logging
import tempfile
from dataclasses import dataclass
from pathlib import Path

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.artifacts import write_json
from marlguard.streams.envspec import GOOD, env_spec
from marlguard.streams.seeds import seed_range

logger = logging.getLogger(__name__)

DEFAULT_OUT = Path("out") / "model_sets"


@dataclass
class ShipConfig:
    """Which sets to build and how: one per env, into ``out``/<execution>/<env>, fitted on data generated
    under ``execution``."""

    envs: tuple[str, ...] = ("spread", "deception")
    epochs: int = 2
    episodes: int = 8800
    out: str | Path = DEFAULT_OUT
    execution: str = DEFAULT_EXECUTION
    models: tuple[str, ...] | None = None  # None: the default models (registry.DEFAULT_MODELS)
    primary: str | None = None  # the set's verdict model; None: by the models' primary_rank


def ship_model_sets(cfg: ShipConfig) -> list[Path]:
    """Builds every set of ``cfg``; returns their folders."""
    folders = []
    with tempfile.TemporaryDirectory(prefix="marlguard-ship-") as tmp:
        for env in cfg.envs:
            out = Path(cfg.out) / cfg.execution / env
            folders.append(build(env, cfg.epochs, cfg.episodes, Path(tmp), out, cfg.execution, cfg.models, cfg.primary))
    return folders


def training_runs(env: str, episodes: int) -> dict[str, tuple[str, float, int, int, int | None]]:
    """name -> (attack, rate, first seed, episodes, compromised agent) of every dataset a set is fitted on."""
    val = seed_range("detector_validation").start
    # The attacked half is split over every good agent as the compromised one: a model trained on agent 0
    # alone missed most overrides of agent 2 (spread AUROC 0.73), and an operator cannot know which it is.
    good = [i for i, role in enumerate(env_spec(env).roles) if role == GOOD]
    runs = {"clean": ("none", 0.0, seed_range("detector_train/clean").take(episodes).start, episodes, None),
            "validation": ("none", 0.0, val, max(200, episodes // 4), None)}
    for k, m in enumerate(good):
        first = seed_range("detector_train/attacked").cell(k, episodes // len(good)).start
        runs[f"random50-m{m}"] = ("random", 0.5, first, episodes // len(good), m)
    return runs


def build(env: str, epochs: int, episodes: int, tmp: Path, out: Path, execution: str = DEFAULT_EXECUTION,
          models: tuple[str, ...] | None = None, primary: str | None = None) -> Path:
    """Generates the datasets of ``env`` under ``execution`` into ``tmp``, fits the set of ``models`` (None:
    the default ones) into ``out``, records how it was made."""
    from marlguard.detector.modelsets.training import FitConfig
    from marlguard.tools.lab.fit import FitJob, fit_datasets
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    runs = training_runs(env, episodes)
    for name, (attack, rate, seed, n, m) in runs.items():
        done = generate_dataset(GenerateConfig(env=env, attack=attack, rate=rate, seed=seed, episodes=n,
                                               compromised=m, run=name, out=tmp / f"{env}-{name}.parquet",
                                               execution=execution))
        logger.info("%s: %d episodes (%d steps) in %.2f s", done.path, done.episodes, done.steps, done.seconds)
    data = tuple(tmp / f"{env}-{name}.parquet" for name in runs if name != "validation")
    cfg = FitConfig(epochs=epochs, primary=primary)  # the default models (registry.DEFAULT_MODELS), as shipped
    if models:
        cfg.models = tuple(models)
    ms = fit_datasets(FitJob(env, data, out, cfg, tmp / f"{env}-validation.parquet"))
    logger.info("model set %s for %s team %s -> %s", ms.id, env, ms.team_id[:12], out)
    _describe(out, env, episodes, epochs, execution, models, primary)
    return out


def _describe(folder: Path, env: str, episodes: int, epochs: int, execution: str,
              models: tuple[str, ...] | None = None, primary: str | None = None) -> None:
    """Records how the set was made (the temporary dataset paths fit wrote mean nothing once deleted)."""
    good = [i for i, role in enumerate(env_spec(env).roles) if role == GOOD]
    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["made_by"] = (f"python -m marlguard.tools.commands.ship_model_sets --env {env} --episodes {episodes} "
                           f"--epochs {epochs} --execution {execution} --out {folder.parent.parent}"
                           + (f" --models {','.join(models)}" if models else "")
                           + (f" --primary {primary}" if primary else ""))
    manifest["train"] = [f"{episodes} clean episodes, detector_train seeds from {seed_range('detector_train').start}, "
                         f"{execution} execution",
                         f"{episodes} random white-box 50 % episodes, compromised agent in turn each of {good} "
                         f"({episodes // len(good)} each), detector_train seeds from {seed_range('detector_train/attacked').start}, "
                         f"{execution} execution"]
    manifest["validation"] = (f"{max(200, episodes // 4)} clean episodes, detector_validation seeds, "
                              f"{execution} execution")
    manifest.pop("created_by", None)
    write_json(path, manifest, indent=1)  # whole or not at all
