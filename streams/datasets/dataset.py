"""Parquet datasets of steps and truth (layout in :mod:`.dataset_schema`).

:class:`DatasetWriter` writes row groups as steps come and the metadata at close, to a temporary file
renamed into place, so a dataset is whole or absent. :func:`read_dataset` checks the file before handing
it out: every failure is one :class:`DatasetError` line naming the file and the problem.
"""

from __future__ import annotations

import contextlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from marlguard.streams.artifacts import PendingFile
from marlguard.streams.datasets.schema import (
    DATASET_VERSION,
    META_PREFIX,
    RETURN_DEFINITION,
    EpisodeInfo,
    step_schema,
)
from marlguard.streams.envspec import ENVS, EnvSpec, env_spec
from marlguard.streams.errors import DatasetError
from marlguard.streams.records import Step, Truth

EXECUTION_KEY = "execution"  # metadata: how the generator executed the team's policy ("soft" or "sampled")

def check_writable(path) -> Path:
    """Fails early, with the file named, when a dataset could not be written at ``path``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = path.with_name(f".{path.name}.{os.getpid()}.probe")
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise DatasetError(f"{path}: cannot write a dataset there ({err.strerror or err})") from None
    if path.is_dir():
        raise DatasetError(f"{path}: is a directory, not a dataset file")
    return path


class DatasetWriter:
    """Writes one environment's steps (and truth) to ``path``; use as a context manager."""

    def __init__(self, path, env: str, team_id: str, seed_range: str, has_truth: bool = True,
                 extra: dict | None = None, row_group_steps: int = 65536):
        self.path, self.spec, self.has_truth = Path(path), env_spec(env), has_truth
        self.meta = {"schema_version": DATASET_VERSION, "env": env, "team_id": team_id, "seed_range": seed_range,
                     "has_truth": has_truth, "return_definition": RETURN_DEFINITION[env], **(extra or {})}
        self.episodes: list[EpisodeInfo] = []
        self.rows = 0
        self._rows: list[tuple[Step, Truth | None]] = []
        self._group = row_group_steps
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._schema = step_schema(self.spec, has_truth)
        self._pending = PendingFile(self.path)  # a temporary name of its own in the same folder
        self._tmp = self._pending.path
        # Dictionary-encode only the string columns: trying it on float columns tripled the write time.
        # Page checksums (CRC32 per data page, verified on read): a corrupted page fails loudly instead of
        # decoding into plausible numbers.
        try:
            self._writer = pq.ParquetWriter(self._tmp, self._schema, compression="zstd",
                                            use_dictionary=["run", "attack", "setting"], write_page_checksum=True)
        except BaseException:
            self._pending.abort()
            raise

    def add(self, step: Step, truth: Truth | None = None) -> None:
        if step.env != self.spec.name:
            raise DatasetError(f"{self.path}: a {step.env} step cannot go into a {self.spec.name} dataset")
        if self.has_truth and truth is None:
            raise DatasetError(f"{self.path}: step {step.episode}/{step.t} has no truth in a dataset with truth")
        self._rows.append((step, truth))
        if len(self._rows) >= self._group:
            self._flush()

    def add_columns(self, columns: dict[str, object]) -> None:
        """Appends rows given as whole columns (the layout of ``dataset_schema``): the fast path."""
        self._flush()
        table = table_from_columns(columns, self._schema)
        self._writer.write_table(table, row_group_size=self._group)
        self.rows += table.num_rows

    def add_episode(self, info: EpisodeInfo) -> None:
        self.episodes.append(info)

    def _flush(self) -> None:
        if self._rows:
            self._writer.write_table(_rows_to_table(self._rows, self.spec, self._schema, self.has_truth))
            self.rows += len(self._rows)
            self._rows = []

    def close(self) -> Path:
        """Writes what is left and the metadata, then moves the file into place."""
        self._flush()
        meta = {**self.meta, "episodes": [e.to_json() for e in self.episodes], "rows": self.rows}
        self._writer.add_key_value_metadata({META_PREFIX + k: json.dumps(v) for k, v in meta.items()})
        self._writer.close()
        return self._pending.commit()

    def abort(self) -> None:
        with contextlib.suppress(Exception):
            self._writer.close()
        self._pending.abort()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *_):
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _rows_to_table(rows, spec: EnvSpec, schema: pa.Schema, has_truth: bool) -> pa.Table:
    steps = [s for s, _ in rows]
    cols: dict[str, object] = {
        "run": [s.run for s in steps],
        "episode": np.fromiter((s.episode for s in steps), np.uint64, len(steps)),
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


@dataclass
class Dataset:
    """A dataset read back: the Arrow table, its metadata and numpy views of its columns."""

    path: Path
    table: pa.Table
    meta: dict
    spec: EnvSpec
    episodes: list[EpisodeInfo]

    @property
    def has_truth(self) -> bool:
        return bool(self.meta["has_truth"])

    @property
    def execution(self) -> str:
        """How the team's actions were executed, "soft" or "sampled" (datasets that record none are soft)."""
        return self.meta.get(EXECUTION_KEY) or "soft"

    def __len__(self) -> int:
        return self.table.num_rows

    def column(self, name: str) -> np.ndarray:
        """A column as numpy; fixed-size lists as 2-D arrays."""
        col = self.table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(col.type):
            return col.values.to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)
        return col.to_numpy(zero_copy_only=False)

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

    def records(self):
        """(Step, Truth | None) per row, in file order."""
        obs = [self.obs(i) for i in range(self.spec.n_agents)]
        actions, rewards = self.actions(), self.rewards()
        apos, lpos = self.agent_pos(), self.landmark_pos()
        run, ep, t, target = (self.column(c) for c in ("run", "episode", "t", "target"))
        truth = [self.column(c) for c in ("overridden", "compromised", "attack", "setting", "rate")] if self.has_truth else None
        for k in range(len(self)):
            step = Step(str(run[k]), int(ep[k]), int(t[k]), self.spec.name, tuple(o[k] for o in obs), actions[k],
                        rewards[k], apos[k], lpos[k], int(target[k]))
            tr = None
            if truth:
                tr = Truth(step.run, step.episode, step.t, bool(truth[0][k]), int(truth[1][k]), str(truth[2][k]),
                           str(truth[3][k]), float(truth[4][k]))
            yield step, tr


def read_dataset(path) -> Dataset:
    """Reads and checks a dataset; DatasetError ``"<path>: <problem>"`` for anything unusable."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset file")
    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)
        raw = pf.metadata.metadata or {}
    except Exception as err:
        raise DatasetError(f"{path}: not a readable Parquet file ({_short(err)})") from None
    meta = _read_meta(path, raw)
    spec = ENVS[meta["env"]]
    want = step_schema(spec, bool(meta["has_truth"]))
    have = pf.schema_arrow
    missing = [f.name for f in want if f.name not in have.names]
    if missing:
        raise DatasetError(f"{path}: missing columns {', '.join(missing)}")
    wrong = [f.name for f in want if not have.field(f.name).type.equals(f.type)]
    if wrong:
        f = want.field(wrong[0])
        raise DatasetError(f"{path}: column {f.name} is {have.field(f.name).type}, expected {f.type}")
    try:
        table = pf.read(columns=want.names).cast(want)
    except Exception as err:
        raise DatasetError(f"{path}: cannot read its rows ({_short(err)})") from None
    episodes = [EpisodeInfo(**e) for e in meta.get("episodes", [])]
    return Dataset(path, table, meta, spec, episodes)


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
    runs = [set(np.unique(np.asarray(d.column("run"), dtype=str)).tolist()) for d in parts]
    for i, d in enumerate(parts):
        shared = runs[i] & set().union(*(r for j, r in enumerate(runs) if j != i))
        if shared:
            raise DatasetError(f"{d.path}: run {sorted(shared)[0]!r} also appears in another dataset; runs must differ")
    table = pa.concat_tables([d.table for d in parts])
    meta = dict(first.meta, episodes=[e for d in parts for e in d.meta.get("episodes", [])])
    path = Path("+".join(str(d.path) for d in parts))
    return Dataset(path, table, meta, first.spec, [e for d in parts for e in d.episodes])


def _read_meta(path: Path, raw: dict) -> dict:
    meta = {}
    for k, v in raw.items():
        key = k.decode("utf-8", "replace")
        if key.startswith(META_PREFIX):
            try:
                meta[key[len(META_PREFIX):]] = json.loads(v)
            except ValueError:
                raise DatasetError(f"{path}: metadata {key} is not JSON") from None
    if "schema_version" not in meta:
        raise DatasetError(f"{path}: not a marlguard dataset (no {META_PREFIX}schema_version metadata)")
    if meta["schema_version"] != DATASET_VERSION:
        raise DatasetError(f"{path}: dataset schema version {meta['schema_version']}, this reader speaks {DATASET_VERSION}")
    for key in ("env", "team_id", "has_truth"):
        if key not in meta:
            raise DatasetError(f"{path}: metadata {META_PREFIX}{key} is missing")
    if meta["env"] not in ENVS:
        raise DatasetError(f"{path}: unknown environment {meta['env']!r} in its metadata")
    return meta


def _short(err: Exception) -> str:
    return (str(err).strip().splitlines() or [type(err).__name__])[0][:200]
