"""Key layout: build/parse round trips, shards partition, liveliness keys name their shards."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st

from marlguard.streams.transport import keys


@given(st.sampled_from(["spread", "deception"]), st.integers(0, 999), st.from_regex(r"[A-Za-z0-9_.-]{1,64}", fullmatch=True),
       st.sampled_from(keys.STREAM_KINDS))
def test_stream_key_round_trip(env, shard, run, kind):
    key = keys.stream_key(env, shard, run, kind)
    assert keys.parse_stream_key(key) == keys.StreamKey(env, shard, run, kind)
    zenoh.KeyExpr(key)  # a valid Zenoh key expression


@pytest.mark.parametrize("bad", ["marlguard/v1/spread/x/run/step", "marlguard/v2/spread/0/run/step",
                                 "marlguard/v1/other/0/run/step", "marlguard/v1/spread/0/run/nope", "a/b"])
def test_parse_rejects_other_keys(bad):
    with pytest.raises(ValueError, match="key"):
        keys.parse_stream_key(bad)


def test_run_ids_that_are_not_key_chunks_are_refused():
    for run in ["a/b", "*", "", "x" * 65, "$x"]:
        with pytest.raises(ValueError):
            keys.stream_key("spread", 0, run, "step")


@given(st.integers(1, 64), st.integers(1, 16), st.integers(0, 10**9))
def test_workers_partition_the_shards(n_shards, n_workers, episode):
    owned = [keys.shards_of_worker(w, n_workers, n_shards) for w in range(n_workers)]
    flat = sorted(s for o in owned for s in o)
    assert flat == list(range(n_shards))
    shard = keys.shard_of(episode, n_shards)
    assert sum(shard in o for o in owned) == 1


def test_worker_keyexprs_match_exactly_their_shards():
    exprs = [zenoh.KeyExpr(e) for e in keys.worker_keyexprs("spread", 1, 3, 8)]
    for shard in range(8):
        key = zenoh.KeyExpr(keys.stream_key("spread", shard, "r", "step"))
        assert any(e.intersects(key) for e in exprs) == (shard % 3 == 1)
    other_env = zenoh.KeyExpr(keys.stream_key("deception", 1, "r", "step"))
    assert not any(e.intersects(other_env) for e in exprs)


def test_detector_liveliness_key_names_its_shards():
    key = keys.detector_alive_key("w1", "spread", 8, [5, 1])
    assert key == "marlguard/v1/alive/detector/w1/spread/8/1.5"
    assert keys.parse_detector_alive(key) == ("spread", 8, {1, 5})
    assert zenoh.KeyExpr(keys.ALIVE_DETECTORS).intersects(zenoh.KeyExpr(key))
    assert keys.parse_detector_alive(keys.alive_key("generator", "g")) is None


def test_diag_keys_live_under_the_diag_root():
    assert zenoh.KeyExpr(keys.DIAG_ALL).intersects(zenoh.KeyExpr(keys.diag_key("tap", "t0")))
