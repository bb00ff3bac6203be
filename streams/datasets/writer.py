"""Writing a dataset as its rows come: steps and episodes in row groups, the metadata at close.

:class:`DatasetWriter` keeps at most a row group of each table in memory (``row_group_steps`` steps,
``row_group_episodes`` episodes), writes them to a folder of a temporary name and renames it into place
at close, so a dataset is whole or absent (``layout.PendingFolder``). An episode id that does not fit an
int64 is refused, with the dataset named.
"""

from __future__ import annotations

import contextlib
import json
from importlib import metadata
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from marlguard.streams.datasets.episodes import TruthTally, episode_schema, episodes_table, metrics_problem
from marlguard.streams.datasets.layout import EPISODES_FILE, FORMAT, META_FILE, STEPS_FILE, PendingFolder
from marlguard.streams.datasets.schema import (
    DATASET_VERSION,
    INT64_MAX,
    META_PREFIX,
    RETURN_DEFINITION,
    EpisodeInfo,
    step_schema,
)
from marlguard.streams.envspec import EnvSpec, env_spec
from marlguard.streams.errors import DatasetError
from marlguard.streams.records import Step, Truth


def _parquet_writer(path: Path, schema: pa.Schema, table: str) -> pq.ParquetWriter:
    # Dictionary-encode only the string columns: trying it on float columns tripled the write time.
    # Page checksums (CRC32 per data page, verified on read): a corrupted page fails loudly instead of
    # decoding into plausible numbers.
    strings = [f.name for f in schema if pa.types.is_string(f.type)]
    # JSON values, as every marlguard.* key: the table's name, so a lone file says where it belongs
    schema = schema.with_metadata({META_PREFIX + "table": json.dumps(table),
                                   META_PREFIX + "schema_version": json.dumps(DATASET_VERSION)})
    return pq.ParquetWriter(path, schema, compression="zstd", use_dictionary=strings, write_page_checksum=True)


class _GroupedWriter:
    """Tables appended in any sizes, written in row groups of ``group`` rows (the last one fewer)."""

    def __init__(self, writer: pq.ParquetWriter, group: int):
        self.writer, self.group = writer, group
        self._tables: list[pa.Table] = []
        self._rows = 0

    def append(self, table: pa.Table) -> None:
        self._tables.append(table)
        self._rows += table.num_rows
        if self._rows >= self.group:
            self.flush(final=False)

    def flush(self, final: bool) -> None:
        if not self._tables:
            return
        table = pa.concat_tables(self._tables)
        n = table.num_rows if final else table.num_rows - table.num_rows % self.group
        if n:
            self.writer.write_table(table.slice(0, n), row_group_size=self.group)
        rest = table.slice(n)
        self._tables, self._rows = ([rest], rest.num_rows) if rest.num_rows else ([], 0)


class DatasetWriter:
    """Writes one environment's steps (and truth) and episodes to the dataset folder ``path``; use as a
    context manager."""

    def __init__(self, path, env: str, team_id: str, seed_range: str, has_truth: bool = True,
                 extra: dict | None = None, row_group_steps: int = 65536, row_group_episodes: int = 65536):
        self.path, self.spec, self.has_truth = Path(path), env_spec(env), has_truth
        self.meta = {"format": FORMAT, "schema_version": DATASET_VERSION, "env": env, "team_id": team_id,
                     "seed_range": seed_range, "has_truth": has_truth, "return_definition": RETURN_DEFINITION[env],
                     "marlguard_version": _version(), **(extra or {})}
        self.rows = self.n_episodes = 0
        self._records: list[tuple[Step, Truth | None]] = []
        self._episodes: list = []
        self._group, self._episode_group = row_group_steps, row_group_episodes
        self._schema = step_schema(self.spec, has_truth)
        self._truth = TruthTally() if has_truth else None
        self._pending = PendingFolder(self.path)
        self._writers: list[pq.ParquetWriter] = []
        try:
            for name, schema, table in ((STEPS_FILE, self._schema, "steps"),
                                        (EPISODES_FILE, episode_schema(self.spec, has_truth), "episodes")):
                self._writers.append(_parquet_writer(self._pending.path / name, schema, table))
        except BaseException:
            self.abort()
            raise
        self._steps = _GroupedWriter(self._writers[0], row_group_steps)
        self._episode_rows = _GroupedWriter(self._writers[1], row_group_episodes)

    def add(self, step: Step, truth: Truth | None = None) -> None:
        if step.env != self.spec.name:
            raise DatasetError(f"{self.path}: a {step.env} step cannot go into a {self.spec.name} dataset")
        if self.has_truth and truth is None:
            raise DatasetError(f"{self.path}: step {step.episode}/{step.t} has no truth in a dataset with truth")
        self._check_id(step.episode)
        self._records.append((step, truth))
        if self._truth is not None:
            self._truth.add_row(step.run, step.episode, truth)
        if len(self._records) >= self._group:
            self._flush_records()

    def add_columns(self, columns: dict[str, object]) -> None:
        """Appends rows given as whole columns (the layout of ``schema.step_schema``): the fast path."""
        self._flush_records()
        episodes = np.asarray(columns["episode"])
        if episodes.size:
            self._check_id(int(episodes.max()))
        self._append_steps(table_from_columns(columns, self._schema))

    def add_episode(self, info: EpisodeInfo) -> None:
        """The episode's row (its truth summary: the truth labels of its steps written so far)."""
        problem = metrics_problem(info, self.spec)
        if problem:
            raise DatasetError(f"{self.path}: {problem}")
        self._check_id(info.episode)
        summary = self._truth.pop(info.run, info.episode) if self._truth is not None else None
        self._episodes.append((info, summary))
        self.n_episodes += 1
        if len(self._episodes) >= self._episode_group:
            self._flush_episodes()

    def _check_id(self, episode: int) -> None:
        if episode > INT64_MAX:
            raise DatasetError(f"{self.path}: episode id {episode} does not fit a signed 64-bit integer (DATASET.md)")

    def _append_steps(self, table: pa.Table) -> None:
        if self._truth is not None:
            self._truth.add_table(table)
        self._steps.append(table)
        self.rows += table.num_rows

    def _flush_records(self) -> None:
        if self._records:
            self._steps.append(_rows_to_table(self._records, self.spec, self._schema, self.has_truth))
            self.rows += len(self._records)
            self._records = []

    def _flush_episodes(self) -> None:
        if self._episodes:
            self._episode_rows.append(episodes_table(self._episodes, self.spec, self.has_truth))
            self._episodes = []

    def close(self) -> Path:
        """Writes what is left and the metadata, then moves the folder into place."""
        self._flush_records()
        self._flush_episodes()
        self._steps.flush(final=True)
        self._episode_rows.flush(final=True)
        for w in self._writers:
            w.close()
        meta = {**self.meta, "rows": self.rows, "episodes": self.n_episodes,
                "files": {"steps": STEPS_FILE, "episodes": EPISODES_FILE}}
        (self._pending.path / META_FILE).write_text(json.dumps(meta, indent=1) + "\n")
        return self._pending.commit()

    def abort(self) -> None:
        for w in self._writers:
            with contextlib.suppress(Exception):
                w.close()
        self._pending.abort()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *_):
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _version() -> str:
    try:
        return metadata.version("marlguard")
    except metadata.PackageNotFoundError:  # a source tree without an install
        return "unknown"


def _rows_to_table(rows, spec: EnvSpec, schema: pa.Schema, has_truth: bool) -> pa.Table:
    steps = [s for s, _ in rows]
    cols: dict[str, object] = {
        "run": [s.run for s in steps],
        "episode": np.fromiter((s.episode for s in steps), np.int64, len(steps)),
        "t": np.fromiter((s.t for s in steps), np.uint32, len(steps)),
    }
    for i in range(spec.n_agents):
        cols[f"obs_{i}"] = np.stack([s.obs[i] for s in steps])
    actions = np.stack([s.actions for s in steps])
    rewards = np.stack([s.rewards for s in steps])
    for i in range(spec.n_agents):
        cols[f"action_{i}"] = actions[:, i]
    for i in range(spec.n_agents):
        cols[f"reward_{i}"] = rewards[:, i]
    cols["agent_pos"] = np.stack([s.agent_pos.reshape(-1) for s in steps])
    cols["landmark_pos"] = np.stack([s.landmark_pos.reshape(-1) for s in steps])
    cols["target"] = np.fromiter((s.target for s in steps), np.int8, len(steps))
    if has_truth:
        truths = [t for _, t in rows]
        cols["overridden"] = np.fromiter((t.overridden for t in truths), bool, len(truths))
        cols["compromised"] = np.fromiter((t.compromised for t in truths), np.int8, len(truths))
        cols["attack"] = [t.attack for t in truths]
        cols["setting"] = [t.setting for t in truths]
        cols["rate"] = np.fromiter((t.rate for t in truths), np.float64, len(truths))
    return table_from_columns(cols, schema)


def table_from_columns(cols: dict[str, object], schema: pa.Schema) -> pa.Table:
    """An Arrow table from numpy columns (2-D arrays become fixed-size lists)."""
    arrays = []
    for f in schema:
        value = cols[f.name]
        if pa.types.is_fixed_size_list(f.type):
            flat = np.ascontiguousarray(value).reshape(-1)
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(flat, f.type.value_type), f.type.list_size))
        else:
            arrays.append(pa.array(value, f.type))
    return pa.Table.from_arrays(arrays, schema=schema)
