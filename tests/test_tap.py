"""`marlguard tap` records a published run; what it reads back equals what was sent."""

from __future__ import annotations

import subprocess
import time

import pytest
import zenoh

from marlguard.streams.codec.frame import decode, encode
from marlguard.streams.datasets.dataset import read_dataset
from marlguard.streams.records import Diagnostic
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.tools.lab.synthetic import synthetic_episode
from tests.conftest import marlguard, stop


def start_tap(endpoint, out, *extra):
    proc = subprocess.Popen(marlguard("tap", "--connect", endpoint, "--env", "deception", "--out", str(out), *extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # tap announces itself once subscribed; only then can the publisher's first record reach it
    line = proc.stderr.readline()
    assert "recording" in line, line + proc.stderr.read()
    return proc


def synth(endpoint, episodes, run="taprun", seed=11, shards=3):
    res = subprocess.run(marlguard("synth", "--connect", endpoint, "--env", "deception", "--episodes", str(episodes),
                                   "--shards", str(shards), "--run", run, "--seed", str(seed)),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr


def expected(episodes, run="taprun", seed=11, shards=3, **mode):
    """What `synth` publishes (``mode``: ``execution=...``; none: synth's default, the generator's)."""
    return [synthetic_episode("deception", run, e, seed + e, 25, shards, attacked=e % 2 == 1, **mode)
            for e in range(episodes)]


def test_tap_records_a_published_run_exactly(router, tmp_path):
    out = tmp_path / "tap.parquet"
    tap = start_tap(router, out, "--episodes", "12")
    synth(router, 12)
    _, err = tap.communicate(timeout=60)
    assert tap.returncode == 0, err
    ds = read_dataset(out)
    want = expected(12)
    rows = sorted(ds.records(), key=lambda r: (r[0].episode, r[0].t))
    assert rows == [pair for _, pairs, _ in want for pair in pairs]
    assert ds.meta["team_id"] == want[0][0].team_id and ds.meta["env"] == "deception"
    by_episode = {e.episode: e for e in ds.episodes}
    for begin, _, end in want:
        info = by_episode[begin.episode]
        assert info.complete and info.to_end("deception") == end and info.to_begin(ds.spec, ds.meta["team_id"], ds.execution) == begin


def test_malformed_payloads_are_counted_reported_and_never_written(router, tmp_path):
    out = tmp_path / "tap.parquet"
    diags = []
    with session(SessionSettings(connect=[router])) as sess:
        sess.declare_subscriber(keys.DIAG_ALL, lambda s: diags.append(decode(s.payload.to_bytes())))
        tap = start_tap(router, out, "--episodes", "3")
        hostile = sess.declare_publisher(keys.stream_key("deception", 0, "taprun", "step"),
                                         congestion_control=zenoh.CongestionControl.BLOCK)
        good_step = expected(1)[0][1][0][0]
        bad = [b"not a marlguard record at all", encode(good_step)[:-2], b"MG\x07" + encode(good_step)[3:],
               encode(expected(1)[0][0])]  # a begin record on a step key
        for payload in bad:
            hostile.put(payload)
        synth(router, 3)
        _, err = tap.communicate(timeout=60)
        time.sleep(0.3)
    assert tap.returncode == 0, err
    reasons = sorted(d.reason for d in diags if isinstance(d, Diagnostic) and d.kind == "reject")
    assert reasons == ["key_mismatch", "magic", "truncated", "version"]
    assert "rejected: key_mismatch 1, magic 1, truncated 1, version 1" in err
    ds = read_dataset(out)
    assert len(ds) == 3 * 25 and all(e.complete for e in ds.episodes)


def test_ctrl_c_writes_what_arrived_and_lists_unfinished_episodes(router, tmp_path):
    from marlguard.streams.transport.publish import RecordPublisher

    out = tmp_path / "partial.parquet"
    tap = start_tap(router, out)
    begin, pairs, end = expected(2)[1]
    with session(SessionSettings(connect=[router])) as sess, RecordPublisher(sess, "deception", "taprun", 3) as pub:
        assert pub.wait_for_subscribers(5.0)
        pub.publish(begin)
        for step, truth in pairs[:10]:
            pub.publish(step)
            pub.publish(truth)
    time.sleep(0.5)
    assert stop(tap) == 0
    err = tap.stderr.read()
    assert "0 complete episodes, 1 incomplete, 10 rows" in err
    ds = read_dataset(out)
    assert len(ds) == 10 and not ds.episodes[0].complete


def test_tap_without_a_router_fails_in_one_line(tmp_path):
    from tests.conftest import free_port

    res = subprocess.run(marlguard("tap", "--connect", f"tcp/127.0.0.1:{free_port()}", "--out", str(tmp_path / "x.parquet")),
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 1  # a runtime failure, not a user error
    assert res.stderr.count("\n") == 1 and "cannot open a Zenoh client session" in res.stderr
    assert not (tmp_path / "x.parquet").exists()


@pytest.mark.parametrize("command", ["router", "tap", "synth", "demo", "bench"])
def test_every_subcommand_explains_itself(command):
    res = subprocess.run(marlguard(command, "--help"), capture_output=True, text=True, timeout=30)
    assert res.returncode == 0 and "usage: marlguard " + command in res.stdout


def _feed(tap, episode) -> None:
    begin, pairs, end = episode
    tap.add(begin)
    for step, truth in pairs:
        tap.add(step)
        tap.add(truth)
    tap.add(end)


def test_the_dataset_takes_its_execution_mode_from_begin(tmp_path):
    """Version-2 begins name the mode, which dataset.json records; a begin of another mode is rejected;
    a version-1 begin (no mode) counts as soft."""
    import dataclasses

    from marlguard.streams.datasets.tap import Tap

    episodes = expected(3, seed=30, shards=1, execution="soft")
    sampled = [(dataclasses.replace(b, execution="sampled"), p, e) for b, p, e in episodes]
    tap = Tap(tmp_path / "sampled", "deception")
    _feed(tap, sampled[0])
    _feed(tap, episodes[1])  # soft: not this dataset's mode
    _feed(tap, sampled[2])
    report = tap.finish()
    assert report.written_episodes == 2 and report.rejects["execution_mismatch"] == 26
    ds = read_dataset(tmp_path / "sampled")
    assert ds.execution == "sampled" and sorted(e.episode for e in ds.episodes) == [0, 2]
    v1 = Tap(tmp_path / "v1", "deception")
    _feed(v1, tuple([dataclasses.replace(episodes[0][0], execution=None), *episodes[0][1:]]))
    assert v1.finish().written_episodes == 1 and read_dataset(tmp_path / "v1").meta["execution"] == "soft"
