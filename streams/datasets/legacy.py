"""Single-file datasets of version 1: one Parquet file of steps, every episode as JSON in its footer.

Still read, never written. The footer grows with the episodes, past pyarrow's default limits for a large
dataset, so it is opened with raised limits; its ``episode`` column is uint64, read as int64 (an id beyond
int64 fails, naming the file).
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from marlguard.streams.datasets.schema import META_PREFIX, EpisodeInfo, step_schema
from marlguard.streams.envspec import ENVS, EnvSpec
from marlguard.streams.errors import DatasetError

LEGACY_VERSION = 1
FOOTER_LIMIT = 2**31 - 1  # bytes (and elements) the footer may hold; pyarrow's defaults refuse large files


def legacy_schema(spec: EnvSpec, has_truth: bool) -> pa.Schema:
    """The column types of a version-1 file: today's, with ``episode`` uint64."""
    schema = step_schema(spec, has_truth)
    return schema.set(schema.get_field_index("episode"), pa.field("episode", pa.uint64()))


def open_single_file(path: Path) -> tuple[dict, pq.ParquetFile, list[EpisodeInfo]]:
    """(metadata, the open file, its episodes) of a version-1 file; DatasetError for anything unusable."""
    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True, thrift_string_size_limit=FOOTER_LIMIT,
                            thrift_container_size_limit=FOOTER_LIMIT)
        raw = pf.metadata.metadata or {}
    except Exception as err:
        raise DatasetError(f"{path}: not a readable Parquet file ({short(err)})") from None
    meta = _read_meta(path, raw)
    try:
        episodes = [EpisodeInfo(**e) for e in meta.pop("episodes", [])]
    except TypeError:
        raise DatasetError(f"{path}: metadata {META_PREFIX}episodes does not hold episodes") from None
    meta["episodes"] = len(episodes)
    return meta, pf, episodes


def _read_meta(path: Path, raw: dict) -> dict:
    meta = {}
    for k, v in raw.items():
        key = k.decode("utf-8", "replace")
        if key.startswith(META_PREFIX):
            try:
                meta[key[len(META_PREFIX):]] = json.loads(v)
            except ValueError:
                raise DatasetError(f"{path}: metadata {key} is not JSON") from None
    if "table" in meta:
        raise DatasetError(f"{path}: the {meta['table']} table of a dataset folder; give the folder {path.parent}")
    if "schema_version" not in meta:
        raise DatasetError(f"{path}: not a marlguard dataset (no {META_PREFIX}schema_version metadata)")
    if meta["schema_version"] != LEGACY_VERSION:
        raise DatasetError(f"{path}: single-file dataset schema version {meta['schema_version']}; single files "
                           f"are version {LEGACY_VERSION}, later versions are folders (DATASET.md)")
    for key in ("env", "team_id", "has_truth"):
        if key not in meta:
            raise DatasetError(f"{path}: metadata {META_PREFIX}{key} is missing")
    if meta["env"] not in ENVS:
        raise DatasetError(f"{path}: unknown environment {meta['env']!r} in its metadata")
    return meta


def short(err: Exception) -> str:
    return (str(err).strip().splitlines() or [type(err).__name__])[0][:200]
