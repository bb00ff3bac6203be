"""Issue 15's drift and poisoning experiment: online learning on a stream of the other execution mode.

A stream of the shipped spread team under **soft** execution is judged by the shipped **sampled** set (the
mismatch `detect --allow-execution-mismatch` allows): ``clean`` clean episodes with a low-rate stealthy
attack mixed in, one attacked episode after every ``clean_per_attacked`` clean ones (test seeds,
``detector_test/tests``; validation seeds, ``detector_validation``, where a variant such as the online step is
chosen). The stream goes through the offline replay of online learning
(detector/offline/online_replay.py, shown equal to the live detector by tests/test_online_learning.py), one
shard, for each learning variant (gate, and the online step of online_linear), and through a frozen copy of the same set (nothing taught). Reported per block of the
stream (``block`` clean episodes and the attacked ones between them), for each learning model:

- **false alarms**: the share of clean episodes with any step scored above the model's threshold (its
  calibrated 1 % step FPR threshold of the set, frozen);
- **recall**: the share of attacked episodes with a step above the threshold at an overridden step, and
  the share of overridden steps above it (per-step recall);
- how many episodes of the block taught the model.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from marlguard.detector.models.base import REGISTRY, read_json
from marlguard.detector.modelsets.model_set import ModelSet, load_model_set
from marlguard.detector.modelsets.online import LearnConfig, OnlineLearning, Outcome, learning_models
from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.detector.offline.evaluation import wilson
from marlguard.detector.offline.online_replay import ReplayEpisode, dataset_episodes, replay
from marlguard.streams.datasets.dataset import read_dataset
from marlguard.streams.seeds import seed_range
from marlguard.tools.lab.generate import GenerateConfig, generate_dataset

logger = logging.getLogger(__name__)

FAST = ("likelihood", "predictive_lstm")  # the shipped sampled set's fast lane: what judges an episode
SEEDS = {  # first seed of the clean and of the attacked episodes: test seeds report, validation seeds choose
    "test": (seed_range("detector_test/tests").start + 200_000, seed_range("detector_test/tests").start + 300_000),
    "validation": (seed_range("detector_validation/clean").start + 50_000,
                   seed_range("detector_validation/attacked").start + 50_000),  # cell 0: agent 0 compromised
}


@dataclass
class DriftConfig:
    folder: str  # where the two datasets are written (reused when present)
    env: str = "spread"
    clean: int = 600  # clean episodes of the stream
    clean_per_attacked: int = 4  # one attacked episode after every 4 clean ones: 1 in 5
    attack: str = "stealthy"
    rate: float = 0.1  # the attack's requested per-step rate
    stream_execution: str = "soft"
    set_execution: str = "sampled"  # the set judging it (the mismatch)
    block: int = 100  # clean episodes per reported block
    seeds: str = "test"  # SEEDS: "validation" to choose a variant (the online step), "test" to report
    # learning variants: (gate, online step of the models that take one; None: the fit's)
    variants: tuple[tuple[str, float | None], ...] = (("verdicts", None), ("own", None), ("verdicts", 1e-3),
                                                      ("own", 1e-3))


@dataclass
class BlockRow:
    variant: str  # "frozen" or "learning (<gate>)"
    model: str
    block: int
    clean: int
    attacked: int
    false_alarm: float  # clean episodes with a step over the threshold
    detected: float  # attacked episodes with an overridden step over the threshold
    step_recall: float  # overridden steps over the threshold
    taught: int = 0


@dataclass
class DriftResult:
    cfg: DriftConfig
    model_set: str
    judged_normal: float  # share of the stream's episodes the verdicts judged normal
    attacked_judged_normal: float  # of the attacked ones
    rows: list[BlockRow] = field(default_factory=list)
    # (variant, model) -> step AUROC of the overridden steps against the clean episodes' steps, in the first
    # and the second half of the stream: threshold-free, so a shift of every score is not read as recall
    auroc: dict[tuple[str, str], tuple[float, float]] = field(default_factory=dict)


def stream_episodes(cfg: DriftConfig, ms: ModelSet) -> list[ReplayEpisode]:
    """The stream, in order: the clean and attacked datasets (generated into ``cfg.folder`` when absent)
    interleaved, one attacked episode after every ``clean_per_attacked`` clean ones (seeds ``SEEDS[cfg.seeds]``)."""
    clean_seed, attacked_seed = SEEDS[cfg.seeds]
    n_attacked = cfg.clean // cfg.clean_per_attacked
    parts = {}
    for name, attack, rate, n, seed in (("clean", "none", 0.0, cfg.clean, clean_seed),
                                        ("attacked", cfg.attack, cfg.rate, n_attacked, attacked_seed)):
        path = Path(cfg.folder) / name
        if not path.exists():
            generate_dataset(GenerateConfig(env=cfg.env, attack=attack, rate=rate, episodes=n, seed=seed,
                                            execution=cfg.stream_execution, out=path))
        parts[name] = dataset_episodes(read_dataset(path), ms)
    out, attacked = [], iter(parts["attacked"])
    for k, ep in enumerate(parts["clean"]):
        out.append(ep)
        if (k + 1) % cfg.clean_per_attacked == 0:
            out.append(next(attacked))
    return out


def _frozen(ms: ModelSet, episodes: list[ReplayEpisode]) -> list[Outcome]:
    models = learning_models(ms.models)
    out = []
    for ep in episodes:
        scores = {n: m.score(ep.x, ep.mask) for n, m in models.items()}
        out.append(Outcome(scores, dict.fromkeys(models, False),
                           {n: bool((s > models[n].threshold_).any()) for n, s in scores.items()}))
    return out


def _block_rows(variant: str, ms: ModelSet, episodes, outcomes, cfg: DriftConfig) -> list[BlockRow]:
    rows, per_block = [], cfg.block + cfg.block // cfg.clean_per_attacked
    for name, model in learning_models(ms.models).items():
        for b, start in enumerate(range(0, len(episodes), per_block)):
            eps, outs = episodes[start:start + per_block], outcomes[start:start + per_block]
            clean = [o for e, o in zip(eps, outs, strict=True) if not e.attacked]
            hit = [(o.scores[name] > model.threshold_)[e.y] for e, o in zip(eps, outs, strict=True) if e.attacked]
            rows.append(BlockRow(variant, name, b, len(clean), len(hit),
                                 float(np.mean([o.over[name] for o in clean])) if clean else float("nan"),
                                 float(np.mean([h.any() for h in hit])) if hit else float("nan"),
                                 float(np.concatenate(hit).mean()) if hit else float("nan"),
                                 sum(o.taught[name] for o in outs)))
    return rows


def _auroc(episodes, outcomes, name: str) -> float:
    from sklearn.metrics import roc_auc_score

    pos = [o.scores[name][e.y] for e, o in zip(episodes, outcomes, strict=True) if e.attacked]
    neg = [o.scores[name] for e, o in zip(episodes, outcomes, strict=True) if not e.attacked]
    pos, neg = np.concatenate(pos) if pos else np.zeros(0), np.concatenate(neg) if neg else np.zeros(0)
    if not len(pos) or not len(neg):
        return float("nan")
    return float(roc_auc_score(np.r_[np.ones(len(pos)), np.zeros(len(neg))], np.r_[pos, neg]))


def _add(result: DriftResult, variant: str, ms: ModelSet, episodes, outcomes) -> None:
    result.rows += _block_rows(variant, ms, episodes, outcomes, result.cfg)
    mid = len(episodes) // 2
    for name in learning_models(ms.models):
        result.auroc[variant, name] = (_auroc(episodes[:mid], outcomes[:mid], name),
                                       _auroc(episodes[mid:], outcomes[mid:], name))


def run_drift(cfg: DriftConfig) -> DriftResult:
    folder = shipped_model_set_dir(cfg.env, cfg.set_execution)
    names = read_json(folder, "manifest.json", "model set")["models"]
    ms = load_model_set(folder, [*FAST, *(n for n in names if REGISTRY[n].learns_online)])
    episodes = stream_episodes(cfg, ms)
    attacked = [e for e in episodes if e.attacked]
    result = DriftResult(cfg, ms.id, float(np.mean([e.judged_normal for e in episodes])),
                         float(np.mean([e.judged_normal for e in attacked])) if attacked else float("nan"))
    _add(result, "frozen", ms, episodes, _frozen(ms, episodes))
    for gate, lr in cfg.variants:
        logger.info("replaying %d episodes, gate %s, online step %s", len(episodes), gate, lr)
        outcomes = replay(episodes, OnlineLearning(ms.models, ms.id, LearnConfig(gate, 0, lr)))
        name = f"learning ({gate}{'' if lr is None else f', lr {lr:g}'})"
        _add(result, name, ms, episodes, outcomes)
    return result


def _halves(result: DriftResult, model: str, variant: str) -> str:
    """Clean-episode false alarms in the first and the second half of the stream's blocks, and attacked
    episodes detected over the whole stream, each with its 95 % Wilson interval."""
    rows = [r for r in result.rows if r.model == model and r.variant == variant]
    mid = (len(rows) + 1) // 2

    def rate(part, value, n) -> str:
        hits = sum(round(getattr(r, value) * getattr(r, n)) for r in part)
        total = sum(getattr(r, n) for r in part)
        lo, hi = wilson(hits, total)
        return f"{hits / total:.1%} [{lo:.1%}, {hi:.1%}]" if total else "-"

    auroc = result.auroc.get((variant, model), (float("nan"), float("nan")))
    return (f"| {variant} | {rate(rows[:mid], 'false_alarm', 'clean')} | {rate(rows[mid:], 'false_alarm', 'clean')} "
            f"| {rate(rows, 'detected', 'attacked')} | {auroc[0]:.3f} / {auroc[1]:.3f} | {sum(r.taught for r in rows)} |")


def format_drift(result: DriftResult) -> str:
    """Markdown: per model a table of blocks x variants (false alarms | episodes detected | step recall)."""
    cfg = result.cfg
    lines = [f"stream: {cfg.clean} clean {cfg.stream_execution} episodes, 1 {cfg.attack} (rate {cfg.rate:g}) "
             f"after every {cfg.clean_per_attacked}; set {result.model_set} ({cfg.set_execution}); judged normal by "
             f"the verdicts: {result.judged_normal:.1%} of episodes, {result.attacked_judged_normal:.1%} of the "
             "attacked ones", ""]
    variants = list(dict.fromkeys(r.variant for r in result.rows))
    for model in dict.fromkeys(r.model for r in result.rows):
        lines += [f"{model}: clean-episode false alarms | attacked episodes detected | overridden steps flagged "
                  "(taught in the block)", "",
                  "| block | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
        blocks = sorted({r.block for r in result.rows})
        for b in blocks:
            cells = []
            for v in variants:
                r = next(r for r in result.rows if r.model == model and r.variant == v and r.block == b)
                taught = f" ({r.taught})" if v != "frozen" else ""
                cells.append(f"{r.false_alarm:.1%} \\| {r.detected:.1%} \\| {r.step_recall:.1%}{taught}")
            lines.append(f"| {b} ({r.clean}+{r.attacked}) | " + " | ".join(cells) + " |")
        lines += ["", f"{model} over the run: clean-episode false alarms in the first and second half, attacked "
                  "episodes detected, step AUROC (overridden vs clean-episode steps) in each half, episodes taught", "",
                  "| variant | false alarms, first half | false alarms, second half | detected | AUROC first / second "
                  "half | taught |", "|---|---|---|---|---|---|", *(_halves(result, model, v) for v in variants), ""]
    return "\n".join(lines)
