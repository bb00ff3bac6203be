"""95 % confidence intervals of a model set's detection metrics, per attack x setting x rate cell.

The steps of one episode are not independent (a window holds the steps before it), so the unit resampled is
the episode: B bootstrap replicates draw the cell's attacked episodes, and the clean test episodes, with
replacement, and each metric's interval is the 2.5 / 97.5 % percentiles of its replicates:

    AUROC          per step within the cell's attacked episodes (positives: overridden steps)
    precision      TP / (TP + FP) over those steps;   recall  TP / (TP + FN)
    FPR clean      flagged steps / steps of the clean test episodes (one interval, shared by every cell)

Episode rates (episodes detected by the per-step flags: a flag at an overridden step; and by the CUSUM:
alarmed at or after the first override) are binomial proportions over the cell's attacked episodes and get Wilson score intervals
(``wilson``, detector/offline/evaluation.py). Each cell also reports its realised rate (overridden steps / steps), since cells are labelled by requested rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marlguard.detector.offline.evaluation import wilson


@dataclass
class IntervalConfig:
    """``boot`` bootstrap replicates drawn from ``seed``'s generator (a fixed seed: the same intervals every
    run); ``model`` the set's model whose flags and scores are measured ("": the set's primary)."""

    boot: int = 1000
    seed: int = 0
    model: str = ""


def _episode_rows(episode: np.ndarray) -> list[np.ndarray]:
    """The row indices of each episode of ``episode`` (a per-row id)."""
    order = np.argsort(episode, kind="stable")
    cuts = np.flatnonzero(np.diff(episode[order])) + 1
    return np.split(order, cuts)


def _step_metrics(s: np.ndarray, f: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(AUROC, precision, recall) of scores ``s`` and flags ``f`` against truth ``y`` (nan where undefined)."""
    from sklearn.metrics import roc_auc_score

    tp, pos, flagged = int((f & y).sum()), int(y.sum()), int(f.sum())
    auroc = float(roc_auc_score(y, s)) if 0 < pos < len(y) else float("nan")
    return auroc, tp / flagged if flagged else float("nan"), tp / pos if pos else float("nan")


def _percentiles(values: np.ndarray) -> list[tuple[float, float]]:
    """Per column of (replicates x metrics) ``values``: the 2.5 / 97.5 % percentiles, ignoring nan."""
    out = []
    for col in values.T:
        col = col[np.isfinite(col)]
        out.append((float(np.percentile(col, 2.5)), float(np.percentile(col, 97.5))) if len(col) else
                   (float("nan"), float("nan")))
    return out


def bootstrap_steps(s, f, y, episode, boot: int, rng: np.random.Generator) -> dict:
    """Point value and episode-bootstrap interval of AUROC, precision and recall of one cell's rows."""
    groups = _episode_rows(np.asarray(episode))
    reps = np.empty((boot, 3))
    for b in range(boot):
        rows = np.concatenate([groups[k] for k in rng.integers(0, len(groups), len(groups))])
        reps[b] = _step_metrics(s[rows], f[rows], y[rows])
    point = _step_metrics(s, f, y)
    return {name: {"value": point[k], "ci95": ci}
            for k, (name, ci) in enumerate(zip(("auroc", "precision", "recall"), _percentiles(reps), strict=True))}


def bootstrap_rate(f, episode, boot: int, rng: np.random.Generator) -> dict:
    """Point value and episode-bootstrap interval of the share of flagged rows ``f`` (a clean FPR)."""
    groups = _episode_rows(np.asarray(episode))
    flagged = np.array([f[g].sum() for g in groups], float)
    steps = np.array([len(g) for g in groups], float)
    reps = np.empty((boot, 1))
    for b in range(boot):
        k = rng.integers(0, len(groups), len(groups))
        reps[b, 0] = flagged[k].sum() / steps[k].sum()
    return {"value": float(flagged.sum() / steps.sum()), "ci95": _percentiles(reps)[0]}


def episode_rate(hits: int, n: int) -> dict:
    return {"value": hits / n if n else float("nan"), "ci95": wilson(hits, n), "episodes": n}


def cell_intervals(ms, w, scores: dict, flags: dict, cfg: IntervalConfig) -> dict:
    """The intervals of every cell of StepIndex ``w`` (rows scored by model set ``ms``) and of the clean FPR."""
    from marlguard.detector.offline.evaluation import episode_delays

    name = cfg.model or ms.primary
    s, f = np.asarray(scores[name], float), np.asarray(flags[name], bool)
    rng = np.random.default_rng(cfg.seed)
    clean = w.clean
    seq = _sequential(ms, scores, w)
    out = {"model_set": ms.id, "model": name, "boot": cfg.boot, "seed": cfg.seed, "execution": ms.execution,
           "fpr_clean": bootstrap_rate(f[clean], w.episode[clean], cfg.boot, rng), "cells": []}
    for cell in w.cells:
        sel = w.in_cell(cell)
        y = w.y[sel].astype(bool)
        detected, _, _ = episode_delays(f[sel], y, w.episode[sel], w.t[sel])
        row = {"attack": cell[0], "setting": cell[1], "rate": cell[2], "realised_rate": float(y.mean()),
               **bootstrap_steps(s[sel], f[sel], y, w.episode[sel], cfg.boot, rng),
               "episodes_detected": episode_rate(int(detected.sum()), len(detected))}
        if seq is not None:
            row["cusum_detected"] = seq(sel)
        out["cells"].append(row)
    return out


def _sequential(ms, scores: dict, w):
    """A function of a cell's row selection -> the CUSUM's detected share with its Wilson interval (None: the
    set has no CUSUM)."""
    from marlguard.detector.models.sequential import sequential_metrics

    if ms.sequential is None:
        return None
    base = scores.agents if ms.sequential.per_agent else scores[ms.sequential.base]

    def detected(sel) -> dict:
        alarms = ms.sequential.alarms(base[sel], w.episode[sel], w.t[sel])
        m = sequential_metrics(alarms, w.y[sel].astype(bool), w.episode[sel], w.t[sel], {}, 0)
        return episode_rate(m["detected_n"], m["episodes"])

    return detected


def intervals_of(models: str | Path, datasets: list[str | Path], cfg: IntervalConfig) -> dict:
    """Scores ``datasets`` (a clean test set and attacked cells, as `marlguard evaluate --keep-data` writes
    them) with the model set in folder ``models`` and returns :func:`cell_intervals`. UsageError: the set
    does not fit the data (env, team, execution mode) or the data has no truth."""
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.offline.scoring import score_dataset
    from marlguard.streams.datasets.dataset import concat_datasets, read_dataset
    from marlguard.streams.errors import UsageError

    ds = concat_datasets([read_dataset(p) for p in datasets])
    ms = load_model_set(models)
    problems = ms.check_stream(ds.meta["env"], ds.meta["team_id"], ds.execution)
    if problems:
        raise UsageError(problems[0])
    if not ds.has_truth:
        raise UsageError(f"{ds.path}: no truth labels: intervals need the overridden steps")
    if cfg.model and cfg.model not in ms.models:
        raise UsageError(f"{models}: has no model {cfg.model} (it has {', '.join(ms.models)})")
    scores, flags, _, w = score_dataset(ds, ms)
    if not w.clean.any():
        raise UsageError("no clean episodes among the datasets: the clean FPR needs them")
    return cell_intervals(ms, w, scores, flags, cfg)


def format_intervals(result: dict) -> str:
    """A markdown table: one row per cell, each figure with its 95 % interval."""
    def pct(m: dict) -> str:
        lo, hi = m["ci95"]
        return f"{100 * m['value']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]" if np.isfinite(m["value"]) else "–"

    def auc(m: dict) -> str:
        lo, hi = m["ci95"]
        return f"{m['value']:.3f} [{lo:.3f}, {hi:.3f}]" if np.isfinite(m["value"]) else "–"

    fpr = result["fpr_clean"]
    lines = [f"model set {result['model_set']} ({result['execution']} execution), model {result['model']}; "
             f"FPR clean % {pct(fpr)}; 95 % intervals: {result['boot']} episode-bootstrap replicates "
             "(AUROC, precision, recall), Wilson (episode rates)", "",
             "| attack | setting | rate | realised % | AUROC | precision % | recall % | episodes detected % "
             "| CUSUM detected % |", "|---|---|---|---|---|---|---|---|---|"]
    for c in result["cells"]:
        cusum = pct(c["cusum_detected"]) if "cusum_detected" in c else "–"
        lines.append(f"| {c['attack']} | {c['setting']} | {c['rate']:.0%} | {100 * c['realised_rate']:.1f} | "
                     f"{auc(c['auroc'])} | {pct(c['precision'])} | {pct(c['recall'])} | "
                     f"{pct(c['episodes_detected'])} | {cusum} |")
    return "\n".join(lines)
