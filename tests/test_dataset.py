"""Parquet datasets: round trip, plain readers, the single-file layout of version 1, the row order, and one
clear line naming the file for every unusable one."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marlguard.streams import metrics
from marlguard.streams.datasets.dataset import DatasetWriter, concat_datasets, read_dataset
from marlguard.streams.datasets.order import episode_order
from marlguard.streams.datasets.schema import ENV_METRICS, INT64_MAX, EpisodeInfo
from marlguard.streams.envspec import ENVS
from marlguard.streams.errors import DatasetError
from marlguard.tools.lab.synthetic import synthetic_episode
from tests.strategies import step_records, truth_records

FIXTURE_V1 = Path(__file__).parent / "fixtures" / "dataset_v1_spread.parquet"


def episodes_of(env="spread", episodes=3, run="ds", steps=25):
    """Soft synthetic episodes: what a DatasetWriter that is given no mode holds (and the v1 fixture was made of)."""
    return [synthetic_episode(env, run, e, 100 + e, steps, attacked=e % 2 == 1, execution="soft")
            for e in range(episodes)]


def write(path, env="spread", episodes=3, step_major=False, **kw):
    """``episodes`` synthetic episodes, episode after episode or (``step_major``) interleaved step by step."""
    eps = episodes_of(env, episodes)
    with DatasetWriter(path, env, "ab" * 32, "demo", **kw) as w:
        order = [(k, t) for t in range(25) for k in range(episodes)] if step_major else \
                [(k, t) for k in range(episodes) for t in range(25)]
        for k, t in order:
            w.add(*eps[k][1][t])
        for begin, _, end in eps:
            w.add_episode(EpisodeInfo.from_records(begin, end))
    return path


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_round_trip_with_metadata(tmp_path, env):
    ds = read_dataset(write(tmp_path / "d", env, row_group_steps=30, row_group_episodes=2))
    eps = episodes_of(env)
    assert list(ds.records()) == [p for _, pairs, _ in eps for p in pairs]
    assert ds.meta["env"] == env and ds.meta["team_id"] == "ab" * 32 and ds.meta["seed_range"] == "demo"
    assert ds.meta["rows"] == 75 and ds.meta["episodes"] == 3 and "team return" in ds.meta["return_definition"]
    assert [e.to_end(env) for e in ds.episodes] == [end for _, _, end in eps]
    assert [e.to_begin(ds.spec, "0" * 64) for e in ds.episodes] == [begin for begin, _, _ in eps]
    assert ds.actions().shape == (75, 3, 5) and ds.agent_pos().shape == (75, 3, 2)
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["dataset.json", "episodes.parquet", "steps.parquet"]
    assert pq.ParquetFile(tmp_path / "d" / "steps.parquet").metadata.num_row_groups == 3  # 30 + 30 + 15


def test_the_episodes_table_summarises_each_episodes_truth(tmp_path):
    ds = read_dataset(write(tmp_path / "d"))
    table = ds.episode_table().to_pylist()
    overridden = ds.column("overridden").reshape(3, 25).sum(axis=1)
    assert [r["overridden_steps"] for r in table] == overridden.tolist()
    assert [(r["attack"], r["setting"], r["rate"], r["compromised"]) for r in table] == \
           [("none", "none", 0.0, -1), ("synthetic", "white", 0.5, 0), ("none", "none", 0.0, -1)]
    assert table[0]["episode"] == 0 and len(table[0]["final_agent_pos"]) == 6


def test_an_incomplete_episode_has_no_end_fields(tmp_path):
    begin, pairs, _ = synthetic_episode("spread", "ds", 7, 1, 25)
    with DatasetWriter(tmp_path / "d", "spread", "ab" * 32, "demo") as w:
        for pair in pairs[:10]:
            w.add(*pair)
        w.add_episode(EpisodeInfo.from_records(begin, None))
    ds = read_dataset(tmp_path / "d")
    row = ds.episode_table().to_pylist()[0]
    assert not row["complete"] and row["n_steps"] is None and row["team_return"] is None
    assert row["overridden_steps"] == 0 and ds.episodes == [EpisodeInfo.from_records(begin, None)]


def test_env_metrics_are_the_shared_definitions():
    for env, spec in ENVS.items():
        t = np.zeros(2, int)
        names = metrics.episode_metrics(env, np.zeros((2, spec.n_agents, 2)), np.zeros((2, spec.n_landmarks, 2)), t)
        assert tuple(names) == ENV_METRICS[env]


def test_plain_readers_open_both_tables(tmp_path):
    """pyarrow with its defaults and duckdb read the files as they are, no marlguard code involved."""
    folder = write(tmp_path / "d", "deception")
    steps = pq.read_table(folder / "steps.parquet")
    assert steps.num_rows == 75 and steps.schema.field("episode").type == pa.int64()
    con = duckdb.connect()
    rows = con.execute(
        f"SELECT e.episode, e.attack, count(*) AS n, sum(CAST(s.overridden AS INT)) AS o, any_value(e.overridden_steps)"
        f" FROM '{folder}/steps.parquet' s JOIN '{folder}/episodes.parquet' e USING (run, episode)"
        f" GROUP BY e.episode, e.attack ORDER BY e.episode").fetchall()
    assert [(r[0], r[1], r[2]) for r in rows] == [(0, "none", 25), (1, "synthetic", 25), (2, "none", 25)]
    assert all(r[3] == r[4] for r in rows)
    assert con.execute(f"SELECT coop_dist FROM '{folder}/episodes.parquet'").fetchall()[0][0] == \
           pytest.approx(read_dataset(folder).episodes[0].metrics["coop_dist"])
    assert json.loads((folder / "dataset.json").read_text())["schema_version"] == 2


def test_a_single_file_dataset_of_version_1_still_reads():
    ds = read_dataset(FIXTURE_V1)
    eps = episodes_of("spread", 3, run="v1", steps=6)
    assert ds.meta["schema_version"] == 1 and ds.meta["episodes"] == 3 and len(ds) == 18
    assert list(ds.records()) == [p for _, pairs, _ in eps for p in pairs]
    assert [e.to_end("spread") for e in ds.episodes] == [end for _, _, end in eps]
    assert ds.table.schema.field("episode").type == pa.int64()
    assert ds.episode_table().num_rows == 3
    assert episode_order(ds).episode.tolist() == np.repeat(np.arange(3), 6).tolist()


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(step_records(env="deception").map(lambda s: dataclasses.replace(s, episode=s.episode >> 1)),
                          truth_records()), min_size=1, max_size=5))
def test_random_steps_round_trip(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("h") / "r"
    with DatasetWriter(path, "deception", "00" * 32, "demo") as w:
        for step, truth in rows:
            w.add(step, truth)
    back = list(read_dataset(path).records())
    assert [s for s, _ in back] == [s for s, _ in rows]


@pytest.mark.parametrize("how", ["step", "columns", "episode"])
def test_an_episode_id_beyond_int64_is_refused_and_nothing_is_left(tmp_path, how):
    begin, pairs, end = synthetic_episode("spread", "ds", INT64_MAX + 1, 0, 3)
    with pytest.raises(DatasetError, match="does not fit a signed 64-bit") as info, \
            DatasetWriter(tmp_path / "d", "spread", "00" * 32, "demo") as w:
        if how == "step":
            w.add(*pairs[0])
        elif how == "columns":
            w.add_columns({"episode": np.array([INT64_MAX + 1], np.uint64)})
        else:
            w.add_episode(EpisodeInfo.from_records(begin, end))
    assert str(tmp_path / "d") in str(info.value)
    assert list(tmp_path.iterdir()) == []


def test_chunks_cut_rows_across_row_groups_and_datasets(tmp_path):
    a = read_dataset(write(tmp_path / "a", row_group_steps=10))
    with DatasetWriter(tmp_path / "b", "spread", "ab" * 32, "demo") as w:
        for _, pairs, _ in episodes_of("spread", 2, run="other"):
            for pair in pairs:
                w.add(*pair)
    both = concat_datasets([a, read_dataset(tmp_path / "b")])
    chunks = list(both.chunks(["run", "t", "obs_0"], rows=7))
    assert [c.num_rows for c in chunks] == [7] * 17 + [6]
    assert pa.concat_tables(chunks).equals(both.table.select(["run", "t", "obs_0"]))
    assert len(both) == 125 and both.meta["rows"] == 125 and both.meta["episodes"] == 3


def test_interleaved_episodes_keep_their_order_and_ids(tmp_path):
    order = episode_order(read_dataset(write(tmp_path / "d", episodes=4, step_major=True)))
    assert order.episode[:8].tolist() == [0, 1, 2, 3, 0, 1, 2, 3] and order.t[:8].tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert order.max_open == 4 and order.last_row.tolist() == [96, 97, 98, 99]


@pytest.mark.parametrize(("rows", "bad"), [
    ([(0, 0), (0, 2), (0, 1)], "row 1 holds step 2, expected step 1"),  # out of order
    ([(0, 0), (0, 1), (1, 0), (0, 0), (0, 1)], "row 3 holds step 0, expected step 2"),  # reappears after its end
    ([(0, 1), (0, 2)], "row 0 holds step 1, expected step 0"),  # no step 0
])
def test_rows_out_of_order_are_one_line_naming_the_row(tmp_path, rows, bad):
    eps = episodes_of("spread", 2)
    with DatasetWriter(tmp_path / "d", "spread", "ab" * 32, "demo") as w:
        for k, t in rows:
            w.add(*eps[k][1][t])
    with pytest.raises(DatasetError) as info:
        episode_order(read_dataset(tmp_path / "d"))
    assert bad in str(info.value) and str(tmp_path / "d") in str(info.value) and "\n" not in str(info.value)


# -- unusable datasets -----------------------------------------------------------------------------------------
def one_line_error(path, names=None) -> str:
    with pytest.raises(DatasetError) as info:
        read_dataset(path)
    msg = str(info.value)
    assert "\n" not in msg and str(names or path) in msg
    return msg


def test_missing_dataset(tmp_path):
    assert "no such dataset" in one_line_error(tmp_path / "nope")


def test_truncated_step_file(tmp_path):
    path = write(tmp_path / "d") / "steps.parquet"
    path.write_bytes(path.read_bytes()[:-100])
    assert "not a readable Parquet file" in one_line_error(tmp_path / "d", path)


def test_not_parquet_at_all(tmp_path):
    path = tmp_path / "d.parquet"
    path.write_text("hello")
    assert "not a readable Parquet file" in one_line_error(path)


def test_a_folder_that_is_not_a_dataset(tmp_path):
    (tmp_path / "d").mkdir()
    assert "no dataset.json" in one_line_error(tmp_path / "d")


def test_a_missing_episodes_file(tmp_path):
    (write(tmp_path / "d") / "episodes.parquet").unlink()
    assert "missing from its dataset folder" in one_line_error(tmp_path / "d", tmp_path / "d" / "episodes.parquet")


def test_the_step_table_alone_names_its_folder(tmp_path):
    msg = one_line_error(write(tmp_path / "d") / "steps.parquet")
    assert "give the folder" in msg


def _rewrite_steps(folder: Path, table: pa.Table):
    pq.write_table(table, folder / "steps.parquet")


def _edit_meta(folder: Path, **changes):
    meta = json.loads((folder / "dataset.json").read_text())
    (folder / "dataset.json").write_text(json.dumps({**meta, **changes}))


def test_missing_columns(tmp_path):
    folder = write(tmp_path / "d")
    _rewrite_steps(folder, read_dataset(folder).table.drop_columns(["obs_1", "overridden"]))
    assert "missing columns obs_1, overridden" in one_line_error(folder, folder / "steps.parquet")


def test_other_schema_version(tmp_path):
    _edit_meta(write(tmp_path / "d"), schema_version=3)
    assert "schema version 3" in one_line_error(tmp_path / "d")


def test_metadata_not_json(tmp_path):
    (write(tmp_path / "d") / "dataset.json").write_text("{half")
    assert "unreadable dataset metadata" in one_line_error(tmp_path / "d")


def test_row_count_differs_from_the_metadata(tmp_path):
    _edit_meta(write(tmp_path / "d"), rows=74)
    assert "holds 75 rows, dataset.json says 74" in one_line_error(tmp_path / "d")


def test_plain_parquet_without_our_metadata(tmp_path):
    path = tmp_path / "plain.parquet"
    pq.write_table(pa.table({"a": [1, 2]}), path)
    assert "not a marlguard dataset" in one_line_error(path)


def test_wrong_observation_size_column(tmp_path):
    _edit_meta(write(tmp_path / "d"), env="deception")  # spread columns under deception metadata
    assert "obs_0" in one_line_error(tmp_path / "d")


def test_a_corrupted_page_fails_when_read_naming_the_file(tmp_path):
    folder = write(tmp_path / "d", row_group_steps=25)
    path = folder / "steps.parquet"
    raw = bytearray(path.read_bytes())
    meta = pq.ParquetFile(path).metadata
    at = meta.row_group(1).column(3).data_page_offset + 40  # inside a data page of obs_0
    raw[at : at + 64] = bytes(64)
    path.write_bytes(bytes(raw))
    ds = read_dataset(folder)
    with pytest.raises(DatasetError, match="cannot read its rows") as info:
        ds.column("obs_0")
    assert str(path) in str(info.value)


# -- writing -------------------------------------------------------------------------------------------------
def test_writer_leaves_nothing_behind_on_failure(tmp_path):
    with pytest.raises(RuntimeError), DatasetWriter(tmp_path / "d", "spread", "00" * 32, "demo") as w:
        _, pairs, _ = synthetic_episode("spread", "ds", 0, 0)
        w.add(*pairs[0])
        raise RuntimeError("generator crashed")
    assert list(tmp_path.iterdir()) == []


def test_writer_refuses_a_step_of_another_environment(tmp_path):
    _, pairs, _ = synthetic_episode("deception", "ds", 0, 0)
    with DatasetWriter(tmp_path / "d", "spread", "00" * 32, "demo") as w, pytest.raises(DatasetError):
        w.add(*pairs[0])


def test_writer_replaces_a_dataset_or_an_old_file_but_never_another_folder(tmp_path):
    write(tmp_path / "d", episodes=3)
    assert len(read_dataset(write(tmp_path / "d", episodes=2))) == 50
    shutil.copy(FIXTURE_V1, tmp_path / "old.parquet")
    assert len(read_dataset(write(tmp_path / "old.parquet", episodes=1))) == 25
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(DatasetError, match="not a marlguard dataset"):
        write(tmp_path / "mine")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "mine", "old.parquet"]
