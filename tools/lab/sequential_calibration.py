"""Re-calibrates a model set's sequential detector to the per-agent CUSUM (detector/models/agent_sequential.py)
over one of its models' per-agent scores, without refitting or re-saving any model: only the manifest's
"sequential" entry (and its "sequential_calibration" record) changes, so every checksum and the set's id stay.

Data: clean episodes (>= MIN_EPISODES) that set h and attacked episodes that choose the drift quantile, all
from the detector_validation seed range (never test seeds: refused), of the set's env, team and execution.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from marlguard.streams.errors import UsageError

logger = logging.getLogger(__name__)

VALIDATION_RANGE = "detector_validation"
BATCH = 16384


def _check(ds, path: Path, ms) -> None:
    from marlguard.streams.seeds import range_of

    outside = {e.seed for e in ds.episodes if (r := range_of(e.seed)) is None or r.name != VALIDATION_RANGE}
    if outside:
        raise UsageError(f"{path}: {len(outside)} episodes are not from the {VALIDATION_RANGE} seeds (e.g. seed "
                         f"{min(outside)}); the sequential detector is calibrated on validation data only")
    problems = ms.check_stream(ds.meta["env"], ds.meta["team_id"], ds.execution)
    if problems:
        raise UsageError(f"{path}: {'; '.join(problems)}")


def describe(ds, path: Path) -> str:
    """One dataset in words: its name, episodes, first seed and execution mode."""
    return (f"{Path(path).name}: {len(ds.episodes)} episodes, seeds from {min(e.seed for e in ds.episodes)}, "
            f"{ds.execution} execution")


def _rows(model, paths: list[Path], ms, described: list[str]) -> tuple:
    """(per-agent scores, dense episode ids, t, overridden, the index of the row's dataset) of every row of
    ``paths``, episodes kept apart; each dataset's :func:`describe` appended to ``described``."""
    from marlguard.detector.windows import windows_of
    from marlguard.streams.datasets.dataset import read_dataset

    parts, offset = [], 0
    for k_path, path in enumerate(paths):
        ds = read_dataset(path)
        _check(ds, Path(path), ms)
        described.append(describe(ds, path))
        w = windows_of(ds, ms.window)
        c = np.concatenate([model.score_agents(w.x[k:k + BATCH], w.mask[k:k + BATCH])[2]
                            for k in range(0, len(w.x), BATCH)])
        parts.append((c, w.episode + offset, w.t, w.y if w.y is not None else np.zeros(len(c), bool),
                      np.full(len(c), k_path)))
        offset += int(w.episode.max()) + 1
    return tuple(np.concatenate([p[j] for p in parts]) for j in range(5))


def recalibrate(folder: Path, clean: list[Path], attacked: list[Path], alpha: float = 0.01,
                base: str | None = None, command: str = "", confidence: float = 0.95):
    """The set in ``folder`` gets a per-agent CUSUM over ``base`` (default: its primary), h from the ``clean``
    datasets (the clean alarm rate <= ``alpha`` at ``confidence``), the increment (a drift quantile or a
    mixture LR) chosen on the ``attacked`` ones; returns it. UsageError: data that is not
    validation data of the set, too few clean episodes, a base without per-agent scores."""
    from marlguard.detector.models.agent_sequential import MIN_EPISODES, AgentCusum
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.streams.artifacts import write_json

    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    base = base or manifest["primary"]
    ms = load_model_set(folder, models=[base])
    model = ms.models[base]
    if not model.per_agent_scores:
        raise UsageError(f"{base} has no per-agent scores: the per-agent CUSUM cannot run over it")
    clean_text, attacked_text = [], []
    c, episode, t, y, _ = _rows(model, clean, ms, clean_text)
    if y.any():
        raise UsageError("the clean datasets hold overridden steps")
    n_clean = len(np.unique(episode))
    if n_clean < MIN_EPISODES:
        raise UsageError(f"{n_clean} clean episodes: h needs at least {MIN_EPISODES}")
    held = _rows(model, attacked, ms, attacked_text)
    seq = AgentCusum(base, agents=[int(a) for a in model.monitored_], alpha=alpha, confidence=confidence)
    seq.choose_increment((c, episode, t), held)
    manifest["sequential"] = seq.state()
    manifest["sequential_calibration"] = {
        "rule": "per-agent CUSUM; h: the smallest h whose share of clean validation episodes with max_t,i S_i,t > h "
                "has a one-sided Clopper-Pearson upper bound (at confidence) <= alpha; increment (a drift quantile "
                "or a mixture LR (rho, lam)): most attacked validation episodes detected at or after their first "
                "override among those with a median delay <= 1 step in each attacked dataset, ties to the earlier "
                "median alarm",
        "alpha": alpha, "confidence": confidence,
        "clean": clean_text, "clean_episodes": n_clean,
        "attacked": attacked_text, "attacked_episodes": int(len(np.unique(held[1]))),
        "made_by": command}
    write_json(folder / "manifest.json", manifest, indent=1)
    logger.info("%s: per-agent CUSUM over %s, %s, h %.4f on %d clean episodes", folder, base,
                {"drift_quantile": seq.drift_quantile, "k": seq.k, "rho": seq.rho, "lam": seq.lam}, seq.h, n_clean)
    return seq
