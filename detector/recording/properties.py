"""The recording properties of a marlguard recording: its episode and why it was flagged, as typed fields.

Written once per file as the Rerun recording property ``episode`` (`RecordingStream.send_property`, one
``AnyValues`` field per dataclass field) and read back by :mod:`.inspect` through the query API, so a
program gets the facts without parsing the markdown document kept for humans. Sequences are per model
(``models``, ``thresholds``, ``max_scores`` aligned) or per flagged step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

PROPERTY = "episode"  # the property's name: entity /__properties/episode


@dataclass(frozen=True)
class EpisodeProperties:
    run: str
    episode: int
    env: str
    team_id: str
    steps: int  # steps recorded
    model_set: str  # the model set's id
    primary: str  # the model whose flags these are
    models: tuple[str, ...]
    thresholds: tuple[float, ...]  # per model
    max_scores: tuple[float, ...]  # per model: the highest score of the episode
    flagged_steps: tuple[int, ...]
    blamed: int  # the compromised agent when truth is known, else the agent blamed most often (-1: none)
    compromised: int  # from truth; -1 when truth is not known
    team_return: float

    def as_values(self) -> dict[str, object]:
        """Field -> a value AnyValues logs with a stable Arrow type (sequences as numpy, even when empty)."""
        out = asdict(self)
        out["thresholds"] = np.asarray(self.thresholds, np.float64)
        out["max_scores"] = np.asarray(self.max_scores, np.float64)
        out["flagged_steps"] = np.asarray(self.flagged_steps, np.int64)
        out["models"] = list(self.models)
        return out

    @classmethod
    def from_values(cls, values: dict[str, list]) -> EpisodeProperties:
        """From the property's columns as read back (every column a list; scalars are lists of one)."""
        kwargs = {}
        for f in fields(cls):
            if str(f.type).startswith("tuple"):  # an empty sequence (no flagged step) may come back as no column
                kwargs[f.name] = tuple(values.get(f.name, ()))
            else:
                kwargs[f.name] = values[f.name][0]
        return cls(**kwargs)
