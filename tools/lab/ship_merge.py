"""One shipped set from parts fitted apart on the same data (``--merge``): the models fitted in separate
processes, so a long fit (the likelihood's budget) runs beside the others'.

The parts must agree on what a set is for: environment, team, execution mode, window, false-positive rate
and the clean validation data of the thresholds; a model may come from one part only. The merged set holds
every part's models as they were fitted and calibrated; its sequential detector is the part's whose base is
the model of highest ``sequential_rank``; its primary is chosen on the attacked validation episodes as a
set fitted whole chooses it (detector/modelsets/primary.py), and its manifest names the parts (``parts``).
"""

from __future__ import annotations

import logging
from pathlib import Path

from marlguard.streams.errors import UsageError

logger = logging.getLogger(__name__)

AGREE = ("env", "team_id", "execution", "window", "fpr")


def merge_sets(parts: list[Path], stage: Path, choice: list[Path], described: str, primary: str | None = None):
    """The set of every model of ``parts`` saved into ``stage``; its primary ``primary``, else chosen on
    the ``choice`` datasets (else by rank)."""
    from marlguard.detector.modelsets.model_set import ModelSet, highest_rank, load_model_set
    from marlguard.detector.modelsets.primary import choose_primary
    from marlguard.detector.modelsets.training import _concat
    from marlguard.detector.windows import windows_of
    from marlguard.streams.datasets.dataset import read_dataset

    sets = [load_model_set(p) for p in parts]
    _check_parts(parts, sets)
    models, budgets = {}, {}
    for ms in sets:
        models.update(ms.models)
        budgets.update(ms.info.get("budgets", {}))
    base = highest_rank(models, "sequential_rank")
    sequential = next((ms.sequential for ms in sets if ms.sequential and ms.sequential.base == base), None)
    first = sets[0]
    info = {"validation": first.info.get("validation"), "validation_steps": first.info.get("validation_steps"),
            "execution": first.execution, "budgets": budgets,
            "parts": [{"id": ms.id, "models": list(ms.models), "made_by": ms.info.get("made_by")} for ms in sets]}
    if primary is None and choice:
        w = _concat([windows_of(read_dataset(p), first.window) for p in choice])
        primary, info["primary_choice"] = choose_primary(models, w, described)
    merged = ModelSet(first.env, first.team_id, models, first.fpr, first.window, info, sequential=sequential,
                      primary=primary or "")
    merged.save(stage)
    logger.info("merged %s into set %s (primary %s, sequential over %s)", ", ".join(ms.id for ms in sets),
                merged.id, merged.primary, base)
    return merged


def _check_parts(parts: list[Path], sets: list) -> None:
    names: dict[str, Path] = {}
    for path, ms in zip(parts, sets, strict=True):
        for key in AGREE:
            if getattr(ms, key) != getattr(sets[0], key):
                raise UsageError(f"{path}: {key} {getattr(ms, key)!r} differs from {parts[0]}'s "
                                 f"{getattr(sets[0], key)!r}: parts of one set must agree")
        if ms.info.get("validation") != sets[0].info.get("validation"):
            raise UsageError(f"{path}: thresholds set on other validation data than {parts[0]}'s")
        for name in ms.models:
            if name in names:
                raise UsageError(f"{name} is in both {names[name]} and {path}: a model may come from one part only")
            names[name] = path
