"""Fitting a model set: split by episode, learn, calibrate thresholds on clean validation episodes.

Rules: every dataset comes from one environment and one team; no dataset of the ``detector_test`` seed
range is ever used here; models of normal behaviour learn from clean episodes only; thresholds are the
(1 - fpr) quantile of scores on clean validation episodes (a dataset of its own, or clean episodes held
out by episode when none is given). What each model is given and asked is read from its class's capability
flags (supervised, has_epochs, has_hidden) and its ``post_fit_choice``, never from lists of names.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from marlguard.detector.models.agent_sequential import AgentCusum
from marlguard.detector.models.base import REGISTRY
from marlguard.detector.models.registry import DEFAULT_MODELS
from marlguard.detector.models.sequential import Cusum
from marlguard.detector.modelsets.budget import ModelBudget, clean_rows_within
from marlguard.detector.modelsets.model_set import ModelSet, highest_rank
from marlguard.detector.modelsets.primary import choose_primary
from marlguard.detector.windows import Windows, windows_of
from marlguard.streams.datasets.dataset import Dataset
from marlguard.streams.errors import UsageError

logger = logging.getLogger(__name__)


@dataclass
class FitConfig:
    models: tuple[str, ...] = DEFAULT_MODELS
    primary: str | None = None  # the model whose flag is the set's verdict; None = by the models' primary_rank
    sequential_base: str | None = None  # the episode-level detector's model; None = by their sequential_rank
    fpr: float = 0.01  # false-positive rate on clean validation steps
    window: int = 4
    seed: int = 0
    epochs: int = 4  # models with has_epochs (the networks)
    hidden: int | None = None  # hidden units of models with has_hidden; None = each model's default
    validation_fraction: float = 0.2  # clean episodes held out when no validation dataset is given
    rule_choice_fraction: float = 0.1  # attacked training episodes held out for post-fit choices (rule, drift)
    episode_alpha: float = 0.01  # sequential detector: fraction of clean validation episodes that may alarm
    episode_confidence: float = 0.95  # per-agent CUSUM: alpha bounds the clean alarm rate at this confidence
    policy: str | None = None  # FILE.onnx, an exported team policy, for models with needs_policy (policy_check)
    budgets: dict[str, ModelBudget] = field(default_factory=dict)  # per-model budgets (budget.py); none: the above
    extra: dict = field(default_factory=dict)

    def budget(self, name: str) -> ModelBudget:
        return self.budgets.get(name) or ModelBudget()


def _check(datasets: list[Dataset]) -> tuple[str, str, str]:
    """(env, team id, execution mode) the datasets share; UsageError for a mix or data that may not train."""
    envs = {d.meta["env"] for d in datasets}
    teams = {d.meta["team_id"] for d in datasets}
    modes = {d.execution for d in datasets}
    if len(modes) > 1:
        raise UsageError("datasets of several execution modes: " + ", ".join(f"{d.path} ({d.execution})" for d in datasets))
    if len(envs) > 1:
        raise UsageError(f"datasets of several environments: {', '.join(sorted(envs))}")
    if len(teams) > 1:
        raise UsageError("datasets of several teams: " + ", ".join(f"{d.path} ({d.meta['team_id'][:12]})" for d in datasets))
    for d in datasets:
        if d.meta.get("seed_range") == "detector_test":
            raise UsageError(f"{d.path} comes from the detector_test seed range: test data never trains or calibrates")
        if not d.has_truth:
            raise UsageError(f"{d.path} has no truth labels")
    return envs.pop(), teams.pop(), modes.pop()


def _clean_rows(d: Dataset) -> np.ndarray:
    return np.asarray(d.column("attack"), dtype=object) == "none"


def _concat(parts: list[Windows]) -> Windows:
    first = parts[0]
    offset, episodes = 0, []
    for w in parts:  # keep episode ids distinct across datasets
        episodes.append(w.episode + offset)
        offset += int(w.episode.max()) + 1 if len(w) else 0
    return Windows(first.spec, np.concatenate([w.x for w in parts]), np.concatenate([w.mask for w in parts]),
                   np.concatenate(episodes), np.concatenate([w.t for w in parts]),
                   np.concatenate([w.y for w in parts]), np.concatenate([w.compromised for w in parts]))


def _check_models(cfg: FitConfig) -> None:
    unknown = [m for m in cfg.models if m not in REGISTRY]
    if unknown:
        raise UsageError(f"unknown models {', '.join(unknown)}; known: {', '.join(sorted(REGISTRY))}")
    if not cfg.models:
        raise UsageError("no model to fit")
    for role, name in (("primary", cfg.primary), ("sequential base", cfg.sequential_base)):
        if name is not None and name not in cfg.models:
            raise UsageError(f"the {role} model {name} is not one of the models fitted ({', '.join(cfg.models)})")
    for name, budget in cfg.budgets.items():
        if name not in cfg.models:
            raise UsageError(f"a budget names {name}, not one of the models fitted ({', '.join(cfg.models)})")
        budget.check(name)


def fit_model_set(train: list[Dataset], validation: Dataset | None, cfg: FitConfig,
                  choice: list[Dataset] | None = None) -> ModelSet:
    """The set of ``cfg.models`` fitted on ``train``, thresholds on ``validation``; its primary is
    ``cfg.primary``, else the model ranking first on the attacked validation episodes ``choice`` (primary.py),
    else the highest primary_rank."""
    env, team, execution = _check(train + ([validation] if validation else []) + list(choice or []))
    _check_models(cfg)
    _check_policies(env, team, execution, cfg)
    w = _concat([windows_of(d, cfg.window) for d in train])
    clean = np.concatenate([_clean_rows(d) for d in train])
    if validation is not None:
        if not _clean_rows(validation).all():
            raise UsageError(f"{validation.path}: a validation dataset must hold clean episodes only")
        val = windows_of(validation, cfg.window)
        fit_rows = np.ones(len(w), bool)
    else:
        held = _held_out_episodes(w.episode[clean], cfg)
        fit_rows = ~(clean & np.isin(w.episode, held))
        val = w.subset(np.flatnonzero(~fit_rows))
    choose_rows = _rule_choice_rows(w, clean, fit_rows, cfg)
    fit_rows &= ~choose_rows
    fit = w.subset(np.flatnonzero(fit_rows))
    fit_clean = clean[fit_rows]
    if not fit_clean.any():
        raise UsageError("no clean episodes to learn normal behaviour from")
    held = w.subset(np.flatnonzero(choose_rows))
    models = {name: _fit_budgeted(name, env, fit, fit_clean, held, val, cfg, (team, execution)) for name in cfg.models}
    info = {"train": [str(d.path) for d in train], "validation": str(validation.path) if validation else "held out",
            "validation_steps": len(val), "execution": execution, **cfg.extra}
    if cfg.budgets:
        info["budgets"] = {name: cfg.budget(name).record() for name in cfg.models}
    primary = cfg.primary or ""
    if not primary and choice:
        described = ", ".join(str(d.path) for d in choice)
        primary, info["primary_choice"] = choose_primary(models, _concat([windows_of(d, cfg.window) for d in choice]),
                                                         described)
    sequential = _fit_sequential(models, val, held, cfg)
    return ModelSet(env, team, models, cfg.fpr, cfg.window, info, sequential=sequential, primary=primary)


def _fit_budgeted(name: str, env: str, fit: Windows, fit_clean: np.ndarray, held: Windows, val: Windows,
                  cfg: FitConfig, data: tuple[str, str]):
    """:func:`_fit_one` on the rows ``name``'s budget gives it (budget.py: its first clean episodes)."""
    rows = clean_rows_within(fit.episode, fit_clean, cfg.budget(name))
    if rows.all():
        return _fit_one(name, env, fit, fit_clean, held, val, cfg, data)
    picked = np.flatnonzero(rows)
    return _fit_one(name, env, fit.subset(picked), fit_clean[picked], held, val, cfg, data)


def _check_policies(env: str, team: str, execution: str, cfg: FitConfig) -> None:
    """Models that read an exported policy load and check it (team, env, agents) before any work."""
    from marlguard.detector.features import feature_size
    from marlguard.streams.envspec import env_spec

    for name in cfg.models:
        cls = REGISTRY[name]
        if cls.needs_policy:
            empty = np.zeros((0, cfg.window, feature_size(env_spec(env))), np.float32)
            cls(env=env, window=cfg.window, **model_params(cls, cfg, team, execution)).fit(empty, empty[..., 0])


def model_params(cls, cfg: FitConfig, team: str = "", execution: str = "soft") -> dict:
    """The training budget ``cfg`` sets for a model of class ``cls``, by its capability flags; a model with
    needs_policy gets ``cfg.policy`` and the data's team and execution mode; its budget (``cfg.budgets``) may
    set its epochs and further parameters."""
    budget = cfg.budget(cls.name)
    params = {"epochs": budget.epochs or cfg.epochs} if cls.has_epochs else {}
    if cls.needs_policy:
        if cfg.policy is None:
            raise UsageError(f"{cls.name} reads an exported team policy: give it (--policy FILE.onnx)")
        params.update(policy=str(cfg.policy), team_id=team, execution=execution)
    if cfg.hidden is not None and cls.has_hidden:
        params["hidden"] = cfg.hidden
    return {**params, **budget.params}


def _fit_one(name: str, env: str, fit: Windows, fit_clean: np.ndarray, held: Windows, val: Windows, cfg: FitConfig,
             data: tuple[str, str] = ("", "soft")):
    """One model fitted on ``fit``, its post-fit choices made on ``held``, its threshold set on ``val``."""
    cls = REGISTRY[name]
    if cls.supervised and not fit.y.any():
        raise UsageError(f"{name} is supervised and the training data holds no overridden step")
    logger.info("%s on %d windows (%d clean, %d overridden)", name, len(fit), int(fit_clean.sum()), int(fit.y.sum()))
    model = cls(env=env, window=cfg.window, seed=cfg.seed, **model_params(cls, cfg, *data)).fit(fit.x, fit.mask, fit.y, fit_clean)
    if len(held) and (choice := model.post_fit_choice(held.x, held.mask, held.y)):
        logger.info("%s %s", name, choice)
    return model.calibrate(val.x, val.mask, cfg.fpr)


def _fit_sequential(models: dict, val: Windows, held: Windows, cfg: FitConfig) -> Cusum | AgentCusum:
    """The episode-level detector over ``cfg.sequential_base`` (default: the model of highest sequential_rank,
    the likelihood when there is one, else the predictive LSTM): per monitored agent (agent_sequential.py)
    when that model has per-agent scores, else over its score; calibrated on clean validation episodes, its
    drift chosen on the held-out attacked training episodes when there are any."""
    base = cfg.sequential_base or highest_rank(models, "sequential_rank")
    model = models[base]
    if model.per_agent_scores:
        sequential = AgentCusum(base, agents=list(model.monitored_), alpha=cfg.episode_alpha,
                                confidence=cfg.episode_confidence)
    else:
        sequential = Cusum(base, alpha=cfg.episode_alpha)

    def inputs(w: Windows) -> np.ndarray:
        return model.score_agents(w.x, w.mask)[2] if model.per_agent_scores else model.score(w.x, w.mask)

    clean_rows = (inputs(val), val.episode, val.t)
    if not len(held):
        return sequential.fit(*clean_rows)
    attacked = (inputs(held), held.episode, held.t, held.y)
    if model.per_agent_scores:
        sequential.choose_increment(clean_rows, attacked)
    else:
        sequential.choose_drift(clean_rows, attacked)
    logger.info("sequential detector over %s: %s chosen on %d held-out attacked episodes", base,
                sequential.state(), len(np.unique(held.episode)))
    return sequential


def _rule_choice_rows(w: Windows, clean: np.ndarray, fit_rows: np.ndarray, cfg: FitConfig) -> np.ndarray:
    """Rows of the attacked training episodes held out (``rule_choice_fraction`` of them) for choices made
    after fitting (the ensemble's combination rule, the sequential detector's drift): made on training-side
    data, never on test data."""
    rows = np.zeros(len(w), bool)
    if cfg.rule_choice_fraction <= 0:
        return rows
    attacked = np.unique(w.episode[~clean & fit_rows])
    if len(attacked) < 10:
        return rows
    n = max(1, int(round(len(attacked) * cfg.rule_choice_fraction)))
    held = np.random.default_rng(cfg.seed + 1).choice(attacked, n, replace=False)
    return np.isin(w.episode, held) & ~clean


def _held_out_episodes(clean_episodes: np.ndarray, cfg: FitConfig) -> np.ndarray:
    episodes = np.unique(clean_episodes)
    n = max(1, int(round(len(episodes) * cfg.validation_fraction)))
    return np.random.default_rng(cfg.seed).choice(episodes, n, replace=False)
