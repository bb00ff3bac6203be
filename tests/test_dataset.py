"""Parquet datasets: round trip, and one clear line naming the file for every unusable one."""

from __future__ import annotations

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marlguard.streams.datasets.dataset import DatasetWriter, read_dataset
from marlguard.streams.datasets.schema import EpisodeInfo
from marlguard.streams.errors import DatasetError
from marlguard.tools.lab.synthetic import synthetic_episode
from tests.strategies import step_records, truth_records


def write(path, env="spread", episodes=3, **kw):
    with DatasetWriter(path, env, "ab" * 32, "demo", **kw) as w:
        for e in range(episodes):
            begin, pairs, end = synthetic_episode(env, "ds", e, 100 + e, 25, attacked=e % 2 == 1)
            for step, truth in pairs:
                w.add(step, truth)
            w.add_episode(EpisodeInfo.from_records(begin, end))
    return path


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_round_trip_with_metadata(tmp_path, env):
    ds = read_dataset(write(tmp_path / "d.parquet", env, row_group_steps=30))
    want = [p for e in range(3) for p in synthetic_episode(env, "ds", e, 100 + e, 25, attacked=e % 2 == 1)[1]]
    assert list(ds.records()) == want
    assert ds.meta["env"] == env and ds.meta["team_id"] == "ab" * 32 and ds.meta["seed_range"] == "demo"
    assert "team return" in ds.meta["return_definition"]
    assert [e.episode for e in ds.episodes] == [0, 1, 2]
    assert ds.actions().shape == (75, 3, 5) and ds.agent_pos().shape == (75, 3, 2)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(step_records(env="deception"), truth_records()), min_size=1, max_size=5))
def test_random_steps_round_trip(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("h") / "r.parquet"
    with DatasetWriter(path, "deception", "00" * 32, "demo") as w:
        for step, truth in rows:
            w.add(step, truth)
    back = list(read_dataset(path).records())
    assert [s for s, _ in back] == [s for s, _ in rows]


def one_line_error(path) -> str:
    with pytest.raises(DatasetError) as info:
        read_dataset(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_missing_file(tmp_path):
    assert "no such dataset file" in one_line_error(tmp_path / "nope.parquet")


def test_truncated_footer(tmp_path):
    path = write(tmp_path / "d.parquet")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])
    assert "not a readable Parquet file" in one_line_error(path)


def test_not_parquet_at_all(tmp_path):
    path = tmp_path / "d.parquet"
    path.write_text("hello")
    assert "not a readable Parquet file" in one_line_error(path)


def _rewrite(path, table: pa.Table, meta: dict):
    pq.write_table(table.replace_schema_metadata(None), path)
    f = pq.ParquetFile(path)
    del f
    writer = pq.ParquetWriter(path, table.schema.remove_metadata())
    writer.write_table(table.replace_schema_metadata(None))
    writer.add_key_value_metadata({f"marlguard.{k}": json.dumps(v) for k, v in meta.items()})
    writer.close()


def test_missing_columns(tmp_path):
    path = write(tmp_path / "d.parquet")
    ds = read_dataset(path)
    _rewrite(path, ds.table.drop_columns(["obs_1", "overridden"]), ds.meta)
    assert "missing columns obs_1, overridden" in one_line_error(path)


def test_other_schema_version(tmp_path):
    path = write(tmp_path / "d.parquet")
    ds = read_dataset(path)
    _rewrite(path, ds.table, {**ds.meta, "schema_version": 2})
    assert "schema version 2" in one_line_error(path)


def test_plain_parquet_without_our_metadata(tmp_path):
    path = tmp_path / "plain.parquet"
    pq.write_table(pa.table({"a": [1, 2]}), path)
    assert "not a marlguard dataset" in one_line_error(path)


def test_wrong_observation_size_column(tmp_path):
    path = write(tmp_path / "d.parquet")
    ds = read_dataset(path)
    meta = {**ds.meta, "env": "deception"}  # spread columns under deception metadata
    _rewrite(path, ds.table, meta)
    assert "obs_0" in one_line_error(path)


def test_writer_leaves_nothing_behind_on_failure(tmp_path):
    path = tmp_path / "d.parquet"
    with pytest.raises(RuntimeError), DatasetWriter(path, "spread", "00" * 32, "demo") as w:
        _, pairs, _ = synthetic_episode("spread", "ds", 0, 0)
        w.add(*pairs[0])
        raise RuntimeError("generator crashed")
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_a_step_of_another_environment(tmp_path):
    _, pairs, _ = synthetic_episode("deception", "ds", 0, 0)
    with DatasetWriter(tmp_path / "d.parquet", "spread", "00" * 32, "demo") as w, pytest.raises(DatasetError):
        w.add(*pairs[0])
