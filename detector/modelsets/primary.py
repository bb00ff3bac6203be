"""Choosing a set's primary model (the one whose flag is the verdict) on attacked validation episodes.

Given attacked validation windows (attack families the supervised models never trained on, from the
validation seeds: never test data), every fitted model scores them and the primary is the model of highest

    AUROC_m = P(s_m(overridden step) > s_m(non-overridden step)),  steps of the attacked episodes pooled,

ties going to the higher ``primary_rank``, then to the model listed first. The choice and every model's
figure go into the set's manifest (``primary_choice``).
"""

from __future__ import annotations

import logging

from marlguard.detector.windows import Windows
from marlguard.streams.errors import UsageError

logger = logging.getLogger(__name__)


def validation_auroc(models: dict, choice: Windows) -> dict[str, float]:
    """Each model's per-step AUROC on ``choice`` (overridden steps against the rest of its attacked episodes)."""
    from sklearn.metrics import roc_auc_score

    if choice.y is None or not choice.y.any() or choice.y.all():
        raise UsageError("the primary-choice episodes need both overridden and non-overridden steps")
    return {name: float(roc_auc_score(choice.y, model.score(choice.x, choice.mask))) for name, model in models.items()}


def choose_primary(models: dict, choice: Windows, described: str) -> tuple[str, dict]:
    """(the primary's name, the manifest's record of the choice) for ``models`` on ``choice`` windows, the
    episodes ``described`` (what they are, for the record)."""
    auroc = validation_auroc(models, choice)
    order = list(models)
    best = max(order, key=lambda n: (round(auroc[n], 6), models[n].primary_rank, -order.index(n)))
    logger.info("primary %s: validation AUROC %s", best, ", ".join(f"{n} {a:.4f}" for n, a in auroc.items()))
    record = {"rule": "highest per-step AUROC on attacked validation episodes of attack families no supervised "
                      "model trained on", "data": described, "steps": len(choice), "auroc": auroc, "chosen": best}
    return best, record
