"""Fitting a model set: split by episode, learn, calibrate thresholds on clean validation episodes.

Rules: every dataset comes from one environment and one team; no dataset of the ``detector_test`` seed
range is ever used here; models of normal behaviour learn from clean episodes only; thresholds are the
(1 - fpr) quantile of scores on clean validation episodes (a dataset of its own, or clean episodes held
out by episode when none is given). What it fits and chooses is logged (INFO) on this module's logger.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from marlguard.detector.models.base import REGISTRY
from marlguard.detector.models.sequential import Cusum
from marlguard.detector.modelsets.model_set import ModelSet
from marlguard.detector.windows import Windows, windows_of
from marlguard.streams.datasets.dataset import Dataset

TORCH_MODELS = ("dense", "binary_lstm", "predictive_lstm", "ensemble")
logger = logging.getLogger(__name__)


@dataclass
class FitConfig:
    models: tuple[str, ...] = ("ensemble",)
    fpr: float = 0.01  # false-positive rate on clean validation steps
    window: int = 4
    seed: int = 0
    epochs: int = 4  # torch models
    hidden: int | None = None  # torch models' hidden units; None = each model's default
    validation_fraction: float = 0.2  # clean episodes held out when no validation dataset is given
    rule_choice_fraction: float = 0.1  # attacked training episodes held out for post-fit choices (rule, drift)
    episode_alpha: float = 0.01  # sequential detector: fraction of clean validation episodes that may alarm
    extra: dict = field(default_factory=dict)


def _check(datasets: list[Dataset]) -> tuple[str, str]:
    envs = {d.meta["env"] for d in datasets}
    teams = {d.meta["team_id"] for d in datasets}
    if len(envs) > 1:
        raise ValueError(f"datasets of several environments: {', '.join(sorted(envs))}")
    if len(teams) > 1:
        raise ValueError("datasets of several teams: " + ", ".join(f"{d.path} ({d.meta['team_id'][:12]})" for d in datasets))
    for d in datasets:
        if d.meta.get("seed_range") == "detector_test":
            raise ValueError(f"{d.path} comes from the detector_test seed range: test data never trains or calibrates")
        if not d.has_truth:
            raise ValueError(f"{d.path} has no truth labels")
    return envs.pop(), teams.pop()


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


def fit_model_set(train: list[Dataset], validation: Dataset | None, cfg: FitConfig) -> ModelSet:
    env, team = _check(train + ([validation] if validation else []))
    unknown = [m for m in cfg.models if m not in REGISTRY]
    if unknown:
        raise ValueError(f"unknown models {', '.join(unknown)}; known: {', '.join(sorted(REGISTRY))}")
    w = _concat([windows_of(d, cfg.window) for d in train])
    clean = np.concatenate([_clean_rows(d) for d in train])
    if validation is not None:
        if not _clean_rows(validation).all():
            raise ValueError(f"{validation.path}: a validation dataset must hold clean episodes only")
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
        raise ValueError("no clean episodes to learn normal behaviour from")
    held = w.subset(np.flatnonzero(choose_rows))
    models = {name: _fit_one(name, env, fit, fit_clean, held, val, cfg) for name in cfg.models}
    info = {"train": [str(d.path) for d in train], "validation": str(validation.path) if validation else "held out",
            "validation_steps": len(val), **cfg.extra}
    sequential = _fit_sequential(models, val, held, cfg)
    return ModelSet(env, team, models, cfg.fpr, cfg.window, info, sequential=sequential)


def _fit_one(name: str, env: str, fit: Windows, fit_clean: np.ndarray, held: Windows, val: Windows,
             cfg: FitConfig):
    """One model fitted on ``fit``, its post-fit choices made on ``held``, its threshold set on ``val``."""
    cls = REGISTRY[name]
    if cls.needs_labels and not fit.y.any():
        raise ValueError(f"{name} is supervised and the training data holds no overridden step")
    kwargs = {"epochs": cfg.epochs} if name in TORCH_MODELS else {}
    if cfg.hidden is not None and name in TORCH_MODELS:
        kwargs["hidden"] = cfg.hidden
    logger.info("fitting %s on %d windows (%d clean, %d overridden)", name, len(fit), int(fit_clean.sum()),
                int(fit.y.sum()))
    model = cls(env=env, window=cfg.window, seed=cfg.seed, **kwargs).fit(fit.x, fit.mask, fit.y, fit_clean)
    if hasattr(model, "choose_rule") and len(held):
        model.choose_rule(held.x, held.mask, held.y)
        logger.info("%s combines its parts by %r (AUROC on %d held-out attacked windows: %s)", name, model.rule_,
                    len(held), ", ".join(f"{a:.4f}" for a in model.rule_auroc_))
    return model.calibrate(val.x, val.mask, cfg.fpr)


def _fit_sequential(models: dict, val: Windows, held: Windows, cfg: FitConfig) -> Cusum:
    """The episode-level detector over the predictive LSTM (else the first model): calibrated on clean
    validation episodes, its drift chosen on the held-out attacked training episodes when there are any."""
    base = "predictive_lstm" if "predictive_lstm" in models else next(iter(models))
    sequential = Cusum(base, alpha=cfg.episode_alpha)
    clean_rows = (models[base].score(val.x, val.mask), val.episode, val.t)
    if not len(held):
        return sequential.fit(*clean_rows)
    sequential.choose_drift(clean_rows, (models[base].score(held.x, held.mask), held.episode, held.t, held.y))
    logger.info("sequential detector over %s: drift quantile %s chosen on %d held-out attacked episodes", base,
                sequential.drift_quantile, len(np.unique(held.episode)))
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
