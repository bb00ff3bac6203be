"""Reading a recording back with rerun's own reader and query API: what it holds and why it was flagged.

The file's recording store is collected (`RrdReader(path).stream().collect()`) and queried as dataframes
(`ChunkStore.reader(...)`, DataFusion): the ``step`` view for what changes per step, the static view for the
summary, the properties for the structured facts. Column names come from the store's schema
(`Schema.column_for(entity, component)`) and components from the archetypes' descriptors, never spelled here.
Recordings written before properties existed read back too (``properties`` is then None).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
from rerun.archetypes import RecordingInfo
from rerun.blueprint.archetypes import ViewBlueprint
from rerun.chunk import RrdReader

from marlguard.detector.recording.properties import PROPERTY, EpisodeProperties
from marlguard.streams.errors import MarlguardError

TEXT_DOCUMENT = rr.TextDocument.descriptor_text().component
TEXT_LOG = rr.TextLog.descriptor_text().component
SCALARS = rr.Scalars.descriptor_scalars().component
POSITIONS = rr.Points2D.descriptor_positions().component
VIEW_NAME = ViewBlueprint.descriptor_display_name().component
RECORDING_NAME = RecordingInfo.descriptor_name().component
INDEX = "step"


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
    application_id: str = ""
    name: str = ""  # the recording's name (shown by the viewer)
    properties: EpisodeProperties | None = None
    views: list[str] = field(default_factory=list)  # the names of the views of the file's default blueprint

    @property
    def first_flag(self) -> int | None:
        return min(s for s, _ in self.flags) if self.flags else None


def read_recording(path) -> RecordingSummary:
    """What a marlguard recording holds; RecordingError (one line) for anything else."""
    path = Path(path)
    try:
        reader = RrdReader(path)
        recordings, blueprints = reader.recordings(), reader.blueprints()
        if len(recordings) != 1:
            raise RecordingError(f"{path}: holds {len(recordings)} recordings, a marlguard recording holds one")
        store = reader.stream(store=recordings[0]).collect()
        found = _Query(store)
        summary = found.static_text("/episode")
        views = _view_names(reader, blueprints)
    except RecordingError:
        raise
    except Exception as err:  # rerun raises its own types for corrupt or foreign files
        raise RecordingError(f"{path}: not a readable Rerun recording ({type(err).__name__}: {err})".replace("\n", " ")) from None
    if not summary:
        raise RecordingError(f"{path}: has no /episode document (not a marlguard recording)")
    entry = recordings[0]
    return RecordingSummary(path, entry.recording_id, found.entities(), summary, found.flags(), found.scores(),
                            found.steps(), entry.application_id, found.name(), found.properties(), views)


class _Query:
    """One recording's store, as two dataframes: the ``step`` view and the static view (properties included)."""

    def __init__(self, store):
        self.schema = store.schema()
        self.timed = store.reader(INDEX).to_arrow_table() if INDEX in self._indexes() else None
        self.static = store.reader(None, contents=["/**", "/__properties/**"]).to_arrow_table()

    def _indexes(self) -> set[str]:
        return {c.name for c in self.schema.index_columns()}

    def _name(self, entity: str, component: str) -> str | None:
        col = self.schema.column_for(entity, component)
        return None if col is None else col.name

    def _timed_column(self, entity: str, component: str) -> tuple[list[int], list]:
        """(steps, values) where ``entity`` has ``component`` on the ``step`` timeline."""
        name = self._name(entity, component)
        if self.timed is None or name is None or name not in self.timed.column_names:
            return [], []
        pairs = [(s, v) for s, v in zip(self.timed[INDEX].to_pylist(), self.timed[name].to_pylist(), strict=True)
                 if v is not None]
        return [int(s) for s, _ in pairs], [v for _, v in pairs]

    def static_text(self, entity: str) -> str:
        name = self._name(entity, TEXT_DOCUMENT)
        if name is None or name not in self.static.column_names or self.static.num_rows == 0:
            return ""
        value = self.static[name][0].as_py()
        return value[0] if value else ""

    def entities(self) -> list[str]:
        return sorted(self.schema.entity_paths())

    def flags(self) -> list[tuple[int, str]]:
        steps, texts = self._timed_column("/log", TEXT_LOG)
        return sorted((s, text) for s, batch in zip(steps, texts, strict=True) for text in batch)

    def steps(self) -> int:
        return len(self._timed_column("/map/agents", POSITIONS)[0])

    def scores(self) -> dict[str, tuple[float, float]]:
        """model -> (highest score, threshold) over the episode."""
        out = {}
        for ent in self.entities():
            if ent.startswith("/scores/") and not ent.endswith("/threshold"):
                values = [v for batch in self._timed_column(ent, SCALARS)[1] for v in batch]
                thresholds = [v for batch in self._timed_column(ent + "/threshold", SCALARS)[1] for v in batch]
                if values:
                    out[ent.removeprefix("/scores/")] = (float(np.max(values)),
                                                         float(thresholds[0]) if thresholds else float("nan"))
        return out

    def _property_values(self, entity: str) -> dict[str, list]:
        """A property's fields (column values as lists) from the static view."""
        cols = [c for c in self.schema.component_columns() if c.is_property and c.entity_path == entity]
        if self.static.num_rows == 0:
            return {}
        return {c.component: self.static[c.name][0].as_py() for c in cols if c.name in self.static.column_names}

    def name(self) -> str:
        value = self._property_values("/__properties").get(RECORDING_NAME)
        return value[0] if value else ""

    def properties(self) -> EpisodeProperties | None:
        values = self._property_values(f"/__properties/{PROPERTY}")
        return EpisodeProperties.from_values(values) if values else None


def _view_names(reader: RrdReader, blueprints) -> list[str]:
    """The display names of the views in the file's blueprint (empty if it has none)."""
    if not blueprints:
        return []
    store = reader.stream(store=blueprints[0]).collect()
    names = [c.name for c in store.schema().component_columns() if c.component == VIEW_NAME]
    table = store.reader("blueprint", contents="/**").to_arrow_table().select(names) if names else None
    return sorted(v[0] for n in names for v in table[n].to_pylist() if v) if table is not None else []
