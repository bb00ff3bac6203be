"""Reading a recording back with rerun's own reader: what it holds and why it was flagged."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from marlguard.streams.errors import MarlguardError


class RecordingError(MarlguardError, ValueError):
    """A file that is not a readable marlguard recording."""


@dataclass
class RecordingSummary:
    path: Path
    recording_id: str
    entities: list[str]
    summary: str  # the episode document
    flags: list[tuple[int, str]]  # (step, message)
    scores: dict[str, tuple[float, float]] = field(default_factory=dict)  # model -> (max score, threshold)
    steps: int = 0

    @property
    def first_flag(self) -> int | None:
        return min(s for s, _ in self.flags) if self.flags else None


def _column(rb, name):
    return rb.column(rb.schema.names.index(name)).to_pylist()


def read_recording(path) -> RecordingSummary:
    """What a marlguard recording holds; RecordingError (one line) for anything else."""
    path = Path(path)
    try:
        reader = RrdReader(path)
        recordings = reader.recordings()
        chunks = list(reader.stream().to_chunks())
    except Exception as err:  # rerun raises its own types for corrupt or foreign files
        raise RecordingError(f"{path}: not a readable Rerun recording ({type(err).__name__}: {err})".replace("\n", " ")) from None
    if len(recordings) != 1:
        raise RecordingError(f"{path}: holds {len(recordings)} recordings, a marlguard recording holds one")
    found = _Contents()
    for ch in chunks:
        found.add(ch.entity_path, ch.to_record_batch())
    if not found.summary:
        raise RecordingError(f"{path}: has no /episode document (not a marlguard recording)")
    return RecordingSummary(path, recordings[0].recording_id, sorted(found.entities), found.summary,
                            sorted(found.flags), found.scores(), found.steps)


class _Contents:
    """What the chunks of one recording hold, gathered entity by entity."""

    def __init__(self):
        self.entities, self.summary, self.flags, self.series, self.steps = set(), "", [], {}, 0

    def add(self, ent: str, rb) -> None:
        self.entities.add(ent)
        names = rb.schema.names
        if ent == "/episode" and "TextDocument:text" in names:
            self.summary = _column(rb, "TextDocument:text")[0][0]
        elif ent == "/log" and "TextLog:text" in names:
            self.flags += [(int(s), t[0]) for s, t in zip(_column(rb, "step"), _column(rb, "TextLog:text"),
                                                           strict=True)]
        elif ent.startswith("/scores/") and "Scalars:scalars" in names:
            self.series.setdefault(ent, []).extend(v[0] for v in _column(rb, "Scalars:scalars"))
        elif ent == "/map/agents" and "step" in names:
            self.steps = max(self.steps, len(_column(rb, "step")))

    def scores(self) -> dict[str, tuple[float, float]]:
        """model -> (highest score, threshold) over the episode."""
        out = {}
        for ent, values in self.series.items():
            if not ent.endswith("/threshold"):
                threshold = self.series.get(ent + "/threshold", [float("nan")])[0]
                out[ent.removeprefix("/scores/")] = (float(np.max(values)), float(threshold))
        return out
