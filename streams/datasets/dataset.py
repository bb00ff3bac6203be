"""Datasets read back (layout, row order and versions: ``streams/DATASET.md``).

:func:`read_dataset` opens a dataset folder (or a single file of version 1) and checks what it can
without reading rows: the metadata, every column's type, the row counts. The :class:`Dataset` it hands
out reads rows only when asked: whole columns (:meth:`Dataset.column`), or every row in chunks of a
bounded size (:meth:`Dataset.chunks`), which is how offline scoring reads millions of steps. Every
failure, while opening or later while reading, is one :class:`DatasetError` line naming the file.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from marlguard.streams.artifacts import read_json
from marlguard.streams.datasets.episodes import episode_infos, episode_schema, episodes_table
from marlguard.streams.datasets.layout import EPISODES_FILE, FORMAT, META_FILE, STEPS_FILE, check_writable
from marlguard.streams.datasets.legacy import legacy_schema, open_single_file, short
from marlguard.streams.datasets.schema import DATASET_VERSION, TRUTH_COLUMNS, EpisodeInfo, step_schema
from marlguard.streams.datasets.writer import DatasetWriter, table_from_columns
from marlguard.streams.envspec import ENVS, EnvSpec
from marlguard.streams.errors import DatasetError
from marlguard.streams.records import Step, Truth

__all__ = ["Dataset", "DatasetWriter", "StringCodes", "check_writable", "concat_datasets", "read_dataset", "table_from_columns"]
EXECUTION_KEY = "execution"  # metadata: how the generator executed the team's policy ("soft" or "sampled")

CHUNK_ROWS = 65536
"""Rows a chunk of :meth:`Dataset.chunks` holds unless told otherwise."""


def to_numpy(col: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A column as numpy; fixed-size lists as 2-D arrays."""
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    if pa.types.is_fixed_size_list(col.type):
        return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)
    return col.to_numpy(zero_copy_only=False)


class StringCodes:
    """Integer codes for a string column read chunk by chunk: a string keeps its code across chunks;
    ``values[code]`` is the string."""

    def __init__(self):
        self._codes: dict[str, int] = {}

    def encode(self, col: pa.ChunkedArray | pa.Array) -> np.ndarray:
        encoded = pc.dictionary_encode(col)
        if isinstance(encoded, pa.ChunkedArray):
            encoded = encoded.combine_chunks()
        lookup = [self._codes.setdefault(v, len(self._codes)) for v in encoded.dictionary.to_pylist()]
        return np.asarray(lookup, np.int64)[encoded.indices.to_numpy(zero_copy_only=False)]

    @property
    def values(self) -> list[str]:
        return list(self._codes)


@dataclass
class StepTable:
    """One Parquet file of step rows, read in batches cast to the current column types (``schema``)."""

    path: Path
    file: pq.ParquetFile
    schema: pa.Schema

    @property
    def rows(self) -> int:
        return self.file.metadata.num_rows

    def batches(self, columns: list[str], rows: int) -> Iterator[pa.Table]:
        target = pa.schema([self.schema.field(c) for c in columns])
        it = self.file.iter_batches(batch_size=rows, columns=columns)
        while True:
            try:
                table = pa.Table.from_batches([next(it)]).cast(target)
            except StopIteration:
                return
            except Exception as err:
                raise DatasetError(f"{self.path}: cannot read its rows ({short(err)})") from None
            yield table


@dataclass
class DatasetPart:
    """One dataset's step table and episodes (a file of them, or a version-1 file's list)."""

    steps: StepTable
    episodes_path: Path | None = None
    legacy_episodes: list[EpisodeInfo] | None = None

    def episode_table(self, spec: EnvSpec, has_truth: bool) -> pa.Table:
        if self.legacy_episodes is not None:
            return episodes_table([(e, None) for e in self.legacy_episodes], spec, has_truth)
        try:
            return pq.read_table(self.episodes_path, page_checksum_verification=True)
        except Exception as err:
            raise DatasetError(f"{self.episodes_path}: cannot read its rows ({short(err)})") from None

    def episodes(self, spec: EnvSpec, has_truth: bool) -> list[EpisodeInfo]:
        if self.legacy_episodes is not None:
            return self.legacy_episodes
        return episode_infos(self.episode_table(spec, has_truth), spec)


@dataclass
class Dataset:
    """A dataset read back: its metadata, and its rows read from disk when asked (parts in order)."""

    path: Path
    meta: dict
    spec: EnvSpec
    parts: list[DatasetPart]

    @property
    def has_truth(self) -> bool:
        return bool(self.meta["has_truth"])

    @property
    def execution(self) -> str:
        """How the team's actions were executed, "soft" or "sampled" (datasets that record none are soft)."""
        return self.meta.get(EXECUTION_KEY) or "soft"

    def __len__(self) -> int:
        return sum(p.steps.rows for p in self.parts)

    @property
    def columns(self) -> list[str]:
        return step_schema(self.spec, self.has_truth).names

    def chunks(self, columns: list[str], rows: int = CHUNK_ROWS) -> Iterator[pa.Table]:
        """``columns`` of every row in file order, as tables of exactly ``rows`` rows (the last one fewer)."""
        pending, have = [], 0
        for part in self.parts:
            for table in part.steps.batches(columns, rows):
                pending.append(table)
                have += table.num_rows
                while have >= rows:
                    joined = pa.concat_tables(pending)
                    yield joined.slice(0, rows)
                    rest = joined.slice(rows)
                    pending, have = ([rest] if rest.num_rows else []), rest.num_rows
        if have:
            yield pa.concat_tables(pending)

    def read_columns(self, columns: list[str]) -> pa.Table:
        """``columns`` of every row, in memory (a few columns of a large dataset; all of a small one)."""
        tables = list(self.chunks(columns))
        if not tables:
            schema = step_schema(self.spec, self.has_truth)
            return pa.schema([schema.field(c) for c in columns]).empty_table()
        return pa.concat_tables(tables)

    @cached_property
    def table(self) -> pa.Table:
        """Every column of every row, in memory: for small datasets (tests, inspection)."""
        return self.read_columns(self.columns)

    def column(self, name: str) -> np.ndarray:
        """A column as numpy; fixed-size lists as 2-D arrays."""
        return to_numpy(self.read_columns([name]).column(0))

    def obs(self, agent: int) -> np.ndarray:
        return self.column(f"obs_{agent}")

    def actions(self) -> np.ndarray:
        """(rows, N, 5) float32."""
        return np.stack([self.column(f"action_{i}") for i in range(self.spec.n_agents)], axis=1)

    def rewards(self) -> np.ndarray:
        return np.stack([self.column(f"reward_{i}") for i in range(self.spec.n_agents)], axis=1)

    def agent_pos(self) -> np.ndarray:
        return self.column("agent_pos").reshape(len(self), self.spec.n_agents, 2)

    def landmark_pos(self) -> np.ndarray:
        return self.column("landmark_pos").reshape(len(self), self.spec.n_landmarks, 2)

    @cached_property
    def episodes(self) -> list[EpisodeInfo]:
        """Every episode's begin and end fields (the episodes table as objects)."""
        return [e for p in self.parts for e in p.episodes(self.spec, self.has_truth)]

    def episode_table(self) -> pa.Table:
        return pa.concat_tables([p.episode_table(self.spec, self.has_truth) for p in self.parts])

    def runs(self) -> set[str]:
        return {r for chunk in self.chunks(["run"]) for r in pc.unique(chunk.column(0)).to_pylist()}

    def records(self) -> Iterator[tuple[Step, Truth | None]]:
        """(Step, Truth | None) per row, in file order."""
        for chunk in self.chunks(self.columns):
            yield from _chunk_records(chunk, self.spec, self.has_truth)


def _chunk_records(chunk: pa.Table, spec: EnvSpec, has_truth: bool) -> Iterator[tuple[Step, Truth | None]]:
    col = {name: to_numpy(chunk.column(name)) for name in chunk.column_names}
    n = spec.n_agents
    actions = np.stack([col[f"action_{i}"] for i in range(n)], axis=1)
    rewards = np.stack([col[f"reward_{i}"] for i in range(n)], axis=1)
    apos = col["agent_pos"].reshape(-1, n, 2)
    lpos = col["landmark_pos"].reshape(-1, spec.n_landmarks, 2)
    truth = [col[c] for c in TRUTH_COLUMNS] if has_truth else None
    for k in range(chunk.num_rows):
        step = Step(str(col["run"][k]), int(col["episode"][k]), int(col["t"][k]), spec.name,
                    tuple(col[f"obs_{i}"][k] for i in range(n)), actions[k], rewards[k], apos[k], lpos[k],
                    int(col["target"][k]))
        tr = None
        if truth:
            tr = Truth(step.run, step.episode, step.t, bool(truth[0][k]), int(truth[1][k]), str(truth[2][k]),
                       str(truth[3][k]), float(truth[4][k]))
        yield step, tr


def read_dataset(path) -> Dataset:
    """Opens and checks a dataset; DatasetError ``"<path>: <problem>"`` for anything unusable."""
    path = Path(path)
    if path.is_dir():
        return _read_folder(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset (neither a dataset folder nor a single-file dataset)")
    meta, pf, episodes = open_single_file(path)
    spec = ENVS[meta["env"]]
    _check_columns(path, pf.schema_arrow, legacy_schema(spec, bool(meta["has_truth"])))
    steps = StepTable(path, pf, step_schema(spec, bool(meta["has_truth"])))
    return Dataset(path, meta, spec, [DatasetPart(steps, legacy_episodes=episodes)])


def _read_folder(path: Path) -> Dataset:
    meta = _folder_meta(path)
    spec, has_truth = ENVS[meta["env"]], bool(meta["has_truth"])
    steps = StepTable(path / STEPS_FILE, _open(path / STEPS_FILE), step_schema(spec, has_truth))
    _check_columns(steps.path, steps.file.schema_arrow, steps.schema)
    episodes = _open(path / EPISODES_FILE)
    _check_columns(path / EPISODES_FILE, episodes.schema_arrow, episode_schema(spec, has_truth))
    for name, have, want in ((STEPS_FILE, steps.rows, meta["rows"]),
                             (EPISODES_FILE, episodes.metadata.num_rows, meta["episodes"])):
        if have != want:
            raise DatasetError(f"{path / name}: holds {have} rows, {META_FILE} says {want}")
    return Dataset(path, meta, spec, [DatasetPart(steps, episodes_path=path / EPISODES_FILE)])


def _folder_meta(path: Path) -> dict:
    if not (path / META_FILE).is_file():
        raise DatasetError(f"{path}: not a marlguard dataset folder (no {META_FILE})")
    meta = read_json(path / META_FILE, "dataset metadata", DatasetError)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DatasetError(f"{path / META_FILE}: not marlguard dataset metadata (no \"format\": \"{FORMAT}\")")
    if meta.get("schema_version") != DATASET_VERSION:
        raise DatasetError(f"{path}: dataset schema version {meta.get('schema_version')}, this reader speaks "
                           f"{DATASET_VERSION} (folders) and 1 (single files)")
    missing = [k for k in ("env", "team_id", "has_truth", "rows", "episodes") if k not in meta]
    if missing:
        raise DatasetError(f"{path / META_FILE}: {', '.join(missing)} missing")
    if meta["env"] not in ENVS:
        raise DatasetError(f"{path / META_FILE}: unknown environment {meta['env']!r}")
    return meta


def _open(path: Path) -> pq.ParquetFile:
    if not path.is_file():
        raise DatasetError(f"{path}: missing from its dataset folder")
    try:
        return pq.ParquetFile(path, page_checksum_verification=True)
    except Exception as err:
        raise DatasetError(f"{path}: not a readable Parquet file ({short(err)})") from None


def _check_columns(path: Path, have: pa.Schema, want: pa.Schema) -> None:
    missing = [f.name for f in want if f.name not in have.names]
    if missing:
        raise DatasetError(f"{path}: missing columns {', '.join(missing)}")
    wrong = [f for f in want if not have.field(f.name).type.equals(f.type)]
    if wrong:
        raise DatasetError(f"{path}: column {wrong[0].name} is {have.field(wrong[0].name).type}, expected {wrong[0].type}")


def concat_datasets(parts: list[Dataset]) -> Dataset:
    """Several datasets of one environment and team as one (rows in the given order), e.g. the clean and
    the attacked test sets of an evaluation; DatasetError when they do not belong together."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    for d in parts[1:]:
        for field in ("env", "team_id", "has_truth"):
            if d.meta[field] != first.meta[field]:
                raise DatasetError(f"{d.path}: {field} {d.meta[field]!r} differs from {first.path}'s {first.meta[field]!r}")
        if d.execution != first.execution:
            raise DatasetError(f"{d.path}: execution {d.execution!r} differs from {first.path}'s {first.execution!r}")
    runs = [d.runs() for d in parts]
    for i, d in enumerate(parts):
        shared = runs[i] & set().union(*(r for j, r in enumerate(runs) if j != i))
        if shared:
            raise DatasetError(f"{d.path}: run {sorted(shared)[0]!r} also appears in another dataset; runs must differ")
    meta = dict(first.meta, rows=sum(len(d) for d in parts), episodes=sum(d.meta["episodes"] for d in parts))
    path = Path("+".join(str(d.path) for d in parts))
    return Dataset(path, meta, first.spec, [p for d in parts for p in d.parts])
