"""Rebuilding the shipped detector model sets from the shipped teams (a maintainer's job), in-process.

For each environment, under one execution mode (generator/rollout/execution.py: every dataset is generated
under it and the set records it): ``episodes`` clean training episodes (8,800 = 220,000 steps, the paper's
size; more when a model's budget asks for more clean episodes: the likelihood learns from clean data only),
``episodes`` randomly-timed white-box 50 % episodes from the detector_train seed range (the compromised agent
each good agent in turn), max(200, episodes / 4) clean validation episodes from detector_validation
(thresholds at 1 % false positives), and, to choose the primary, attacked validation episodes of attack
families no supervised model trains on (``choice``, detector_validation/attacked seeds). Then two sets:

- the **default** set (``OUT/<mode>/<env>``): what a defender who sees only the streams runs, ``SET_MODELS``
  of the mode (sampled: every model of the paper, the black-box likelihood and river's online models; soft:
  the ensemble), each model with its budget (``budgets``, detector/modelsets/budget.py);
- the **owner's** set (``OUT/owner/<mode>/<env>``, ship_owner.py): ``policy_check`` on the team's exported
  policy, which the set carries.

The datasets go to a temporary folder (or ``data``, kept and reused): they are regenerated, never committed.
OUT defaults to out/model_sets under the working directory; the shipped sets (detector/model_sets) change only
when that folder is named (`make refresh-shipped`).
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

from marlguard.detector.modelsets.budget import ModelBudget
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.artifacts import write_json
from marlguard.streams.envspec import GOOD, env_spec
from marlguard.streams.seeds import seed_range

logger = logging.getLogger(__name__)

DEFAULT_OUT = Path("out") / "model_sets"
TRAINED_ON = ("random",)  # the attack families the supervised models learn from
SETS = ("default", "owner")

# The default set's models per mode (issue 14: soft sets only for the reference, policy_check and the ensemble).
SET_MODELS = {
    "sampled": ("likelihood", "ensemble", "dense", "binary_lstm", "predictive_lstm", "random_forest", "svm", "knn",
                "online_hst", "online_linear"),
    "soft": ("ensemble",),
}


def shipped_budgets() -> dict[str, ModelBudget]:
    """The per-model budgets of the shipped sets (every other model: ``epochs`` and all training episodes).

    likelihood: 20 epochs on 20,000 clean episodes (at the common 3 epochs on 8,800 it stays 0.02-0.03 AUROC
    below the white-box reference in spread, detector/RESULTS.md); random_forest: 20 trees of depth 8 and knn:
    a memory of 3,000 windows, to keep a set within its 5 MB (the class defaults, 40 trees of depth 14 and
    20,000 windows, take several MB each; detector/RESULTS.md, "Shipped sets (sampled)")."""
    return {"likelihood": ModelBudget(epochs=20, clean_episodes=20_000),
            "random_forest": ModelBudget(params={"trees": 20, "depth": 8}),
            "knn": ModelBudget(params={"memory": 3000})}


@dataclass
class ShipConfig:
    """Which sets to build and how: one of each of ``sets`` per env, fitted on data generated under
    ``execution``. ``models`` None: ``SET_MODELS`` of the mode; ``primary`` None: chosen on the ``choice``
    validation episodes ((attack, setting, rate), ``choice_episodes`` each; None: max(50, episodes / 20)),
    by primary_rank when ``choice`` is empty; ``budgets`` per model (default: :func:`shipped_budgets`, those of
    models not in the set ignored); ``data`` None: a temporary folder, else datasets kept and reused there."""

    envs: tuple[str, ...] = ("spread", "deception")
    epochs: int = 2
    episodes: int = 8800
    out: str | Path = DEFAULT_OUT
    execution: str = DEFAULT_EXECUTION
    models: tuple[str, ...] | None = None
    primary: str | None = None
    budgets: dict[str, ModelBudget] = field(default_factory=shipped_budgets)
    choice: tuple[tuple[str, str, float], ...] = (("timed", "white", 0.25), ("counterfactual", "black", 0.25))
    choice_episodes: int | None = None
    sets: tuple[str, ...] = SETS
    data: str | Path | None = None
    merge: tuple[str | Path, ...] = ()  # folders OUT of parts fitted apart: the default set merges theirs (ship_merge.py)

    def set_models(self) -> tuple[str, ...]:
        return tuple(self.models) if self.models else SET_MODELS[self.execution]

    def set_budgets(self) -> dict[str, ModelBudget]:
        """Every model's budget in the set: its own, and ``episodes`` clean episodes where that names none
        (so a model's larger clean budget never enlarges the others' training data)."""
        out = {}
        for m in self.set_models():
            b = self.budgets.get(m) or ModelBudget()
            out[m] = b if b.clean_episodes is not None else replace(b, clean_episodes=self.episodes)
        return out

    def clean_episodes(self) -> int:
        """Clean training episodes to generate: ``episodes``, or more when a model's budget asks for more."""
        asked = [b.clean_episodes for b in self.set_budgets().values() if b.clean_episodes]
        return max([self.episodes, *asked])

    def n_choice(self) -> int:
        return self.choice_episodes if self.choice_episodes is not None else max(50, self.episodes // 20)


def ship_model_sets(cfg: ShipConfig) -> list[Path]:
    """Builds every set of ``cfg``; returns their folders."""
    from marlguard.streams.errors import UsageError

    unknown = sorted(set(cfg.sets) - set(SETS))
    if unknown or not cfg.sets:
        raise UsageError(f"unknown sets {', '.join(unknown) or '(none given)'}; known: {', '.join(SETS)}")
    folders = []
    with tempfile.TemporaryDirectory(prefix="marlguard-ship-") as tmp:
        data = Path(cfg.data) if cfg.data else Path(tmp)
        data.mkdir(parents=True, exist_ok=True)
        for env in cfg.envs:
            if "default" in cfg.sets:
                folders.append(merge(env, cfg, data) if cfg.merge else build(env, cfg, data))
            if "owner" in cfg.sets:
                from marlguard.tools.lab.ship_owner import build_owner

                folders.append(build_owner(env, cfg, data))
    return folders


Run = tuple[str, str, float, int, int, int | None]  # attack, setting, rate, first seed, episodes, compromised


def training_runs(env: str, episodes: int, clean_episodes: int | None = None) -> dict[str, Run]:
    """name -> (attack, setting, rate, first seed, episodes, compromised agent) of every dataset a set is
    fitted on (``clean_episodes`` None: ``episodes``)."""
    # The attacked half is split over every good agent as the compromised one: a model trained on agent 0
    # alone missed most overrides of agent 2 (spread AUROC 0.73), and an operator cannot know which it is.
    good = _good(env)
    n_clean = clean_episodes or episodes
    runs = {"clean": ("none", "white", 0.0, seed_range("detector_train/clean").take(n_clean).start, n_clean, None),
            "validation": ("none", "white", 0.0, seed_range("detector_validation/clean").start,
                           max(200, episodes // 4), None)}
    for k, m in enumerate(good):
        first = seed_range("detector_train/attacked").cell(k, episodes // len(good)).start
        runs[f"random50-m{m}"] = ("random", "white", 0.5, first, episodes // len(good), m)
    return runs


def choice_runs(cfg: ShipConfig) -> dict[str, Run]:
    """name -> run of the attacked validation datasets that choose the primary (cell k of detector_validation's
    attacked slice for the k-th of ``cfg.choice``; the attack's default compromised agent)."""
    cells = seed_range("detector_validation/attacked")
    return {f"choice-{a}-{s}-{r:g}": (a, s, r, cells.cell(k, cfg.n_choice()).start, cfg.n_choice(), None)
            for k, (a, s, r) in enumerate(cfg.choice)}


def held_out_families() -> list[str]:
    """Every registered attack family no supervised model of a shipped set trains on."""
    from marlguard.generator.attacks import ATTACKS

    return [name for name in ATTACKS if name != "none" and name not in TRAINED_ON]


def generate_runs(env: str, runs: dict[str, Run], data: Path, execution: str) -> dict[str, Path]:
    """Each run's dataset in ``data`` (one already there from the same run, as its metadata says, is reused)."""
    from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

    paths = {}
    for name, (attack, setting, rate, seed, n, m) in runs.items():
        gen = GenerateConfig(env=env, attack=attack, setting=setting, rate=rate, seed=seed, episodes=n,
                             compromised=m, run=name, out=data / f"{env}-{execution}-{name}.parquet",
                             execution=execution)
        paths[name] = Path(gen.out)
        if _same_run(paths[name], gen):
            logger.info("%s: reused", gen.out)
            continue
        done = generate_dataset(gen)
        logger.info("%s: %d episodes (%d steps) in %.2f s", done.path, done.episodes, done.steps, done.seconds)
    return paths


def _same_run(path: Path, gen) -> bool:
    """Whether ``path`` holds the dataset ``gen`` makes: the same generate command, the shipped team's."""
    if not path.exists():
        return False
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.streams.datasets.dataset import read_dataset

    meta = read_dataset(path).meta
    return meta.get("created_by") == gen.command() and meta.get("team_id") == load_shipped(gen.env).team_id


def build(env: str, cfg: ShipConfig, data: Path) -> Path:
    """Generates the datasets of ``env`` under ``cfg.execution`` into ``data``, fits the default set into
    OUT/<mode>/<env>, records how it was made."""
    from marlguard.detector.modelsets.training import FitConfig
    from marlguard.tools.lab.fit import FitJob, fit_datasets

    out = Path(cfg.out) / cfg.execution / env
    runs = training_runs(env, cfg.episodes, cfg.clean_episodes())
    paths = generate_runs(env, runs, data, cfg.execution)
    models = cfg.set_models()
    choosing = cfg.primary is None and len(models) > 1 and bool(cfg.choice)
    choice = generate_runs(env, choice_runs(cfg), data, cfg.execution) if choosing else {}
    fit_cfg = FitConfig(models=models, epochs=cfg.epochs, primary=cfg.primary, budgets=cfg.set_budgets())
    train = tuple(p for name, p in paths.items() if name != "validation")
    stage = out.with_name(out.name + ".partial")
    shutil.rmtree(stage, ignore_errors=True)
    ms = fit_datasets(FitJob(env, train, stage, fit_cfg, paths["validation"], tuple(choice.values())))
    replace_folder(stage, out)
    logger.info("model set %s for %s team %s -> %s (primary %s)", ms.id, env, ms.team_id[:12], out, ms.primary)
    describe(out, env, cfg, runs, choice_runs(cfg) if choosing else {})
    return out


def merge(env: str, cfg: ShipConfig, data: Path) -> Path:
    """The default set of ``env`` merged from the parts' sets ``<part>/<mode>/<env>`` (fitted apart on the
    same data, ship_merge.py), its primary chosen on the ``choice`` validation episodes; OUT/<mode>/<env>."""
    from marlguard.tools.lab.ship_merge import merge_sets

    out = Path(cfg.out) / cfg.execution / env
    choosing = cfg.primary is None and bool(cfg.choice)
    choice = generate_runs(env, choice_runs(cfg), data, cfg.execution) if choosing else {}
    stage = out.with_name(out.name + ".partial")
    shutil.rmtree(stage, ignore_errors=True)
    parts = [Path(p) / cfg.execution / env for p in cfg.merge]
    merge_sets(parts, stage, list(choice.values()), ", ".join(str(p) for p in choice.values()), cfg.primary)
    replace_folder(stage, out)
    describe(out, env, cfg, training_runs(env, cfg.episodes, cfg.clean_episodes()), choice_runs(cfg) if choosing else {})
    return out


def replace_folder(stage: Path, out: Path) -> None:
    """``out`` becomes the set fitted into ``stage`` (the old set's files gone: a set's checksums cover
    every file of its folder, so no stale model may stay beside the new ones)."""
    if out.exists():
        shutil.rmtree(out)
    stage.rename(out)


def made_by(env: str, cfg: ShipConfig, sets: str) -> str:
    line = (f"python -m marlguard.tools.commands.ship_model_sets --env {env} --episodes {cfg.episodes} "
            f"--epochs {cfg.epochs} --execution {cfg.execution} --out {cfg.out} --sets {sets}")
    if sets != "default":
        return line
    if cfg.merge:
        line += " --merge " + " ".join(str(p) for p in cfg.merge)
    if cfg.models:
        line += f" --models {','.join(cfg.models)}"
    if cfg.primary:
        line += f" --primary {cfg.primary}"
    if cfg.choice != ShipConfig.choice or cfg.choice_episodes is not None:
        cells = ",".join(f"{a}:{s}:{r:g}" for a, s, r in cfg.choice) or "none"
        line += f" --choice {cells}" + (f" --choice-episodes {cfg.choice_episodes}" if cfg.choice_episodes else "")
    if cfg.budgets != shipped_budgets():
        line += " (budgets: as recorded under budgets)"
    return line


def describe(folder: Path, env: str, cfg: ShipConfig, runs: dict[str, Run], choice: dict[str, Run],
             sets: str = "default") -> None:
    """Records how the set was made (the temporary dataset paths fit wrote mean nothing once deleted)."""
    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["made_by"] = made_by(env, cfg, sets)
    manifest["train"] = [_run_line(name, run, cfg.execution) for name, run in runs.items() if name != "validation"]
    manifest["validation"] = _run_line("validation", runs["validation"], cfg.execution)
    manifest["held_out_families"] = held_out_families()
    manifest["held_out_note"] = (f"every supervised model trains on {', '.join(TRAINED_ON)} attacks only; "
                                 f"{', '.join(held_out_families())} are never trained on")
    if "primary_choice" in manifest:
        manifest["primary_choice"]["data"] = [_run_line(name, run, cfg.execution) for name, run in choice.items()]
    elif cfg.primary:
        manifest["primary_reason"] = f"set by --primary {cfg.primary}"
    manifest.pop("created_by", None)
    write_json(path, manifest, indent=1)  # whole or not at all


def _run_line(name: str, run: Run, execution: str) -> str:
    attack, setting, rate, seed, n, m = run
    what = "clean" if attack == "none" else f"{attack} {setting}-box {rate * 100:g} %"
    agent = "" if m is None else f", compromised agent {m}"
    return f"{name}: {n} {what} episodes, seeds from {seed}{agent}, {execution} execution"


def _good(env: str) -> list[int]:
    return [i for i, role in enumerate(env_spec(env).roles) if role == GOOD]
