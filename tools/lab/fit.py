"""Fitting a detector model set from dataset files: read them, check they are of the set's environment, fit
(detector/modelsets/training.py: thresholds on clean validation episodes for the configured false-positive
rate), save. What `marlguard fit` and the shipped-set rebuild both call."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from marlguard.streams.errors import MarlguardError, UsageError

if TYPE_CHECKING:
    from marlguard.detector.modelsets.training import FitConfig

logger = logging.getLogger(__name__)


@dataclass
class FitJob:
    """Training datasets ``data`` (clean, and attacked ones for supervised models), an optional clean
    ``validation`` dataset for the thresholds (None: clean episodes held out by episode), the fit settings,
    the folder the set is saved to, and attacked validation datasets ``choice`` that choose the primary when
    the settings name none (empty: by primary_rank)."""

    env: str
    data: tuple[str | Path, ...]
    out: str | Path
    config: FitConfig
    validation: str | Path | None = None
    choice: tuple[str | Path, ...] = ()


def fit_datasets(job: FitJob):
    """The fitted and saved model set. UsageError: a dataset of another environment, or one the fit refuses
    (several teams, test seeds, an unknown model)."""
    from marlguard.detector.modelsets.training import fit_model_set
    from marlguard.streams.datasets.dataset import read_dataset

    train = [read_dataset(p) for p in job.data]
    validation = read_dataset(job.validation) if job.validation else None
    choice = [read_dataset(p) for p in job.choice]
    for d in train + ([validation] if validation else []) + choice:
        if d.meta["env"] != job.env:
            raise UsageError(f"{d.path} is a {d.meta['env']} dataset, not {job.env}")
    try:
        ms = fit_model_set(train, validation, job.config, choice)
    except MarlguardError:
        raise
    except ValueError as err:
        raise UsageError(str(err)) from None
    ms.save(job.out)
    return ms
