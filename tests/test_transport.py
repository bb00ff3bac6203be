"""Three processes on loopback: `marlguard router`, a publisher and a subscriber."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

from marlguard.streams.transport import keys
from tests.conftest import free_port, marlguard, start_router, stop


def test_fifty_episodes_arrive_whole_in_order_and_every_process_exits(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint)
    try:
        probe = subprocess.Popen([sys.executable, "-m", "tests.stream_probe", endpoint, keys.env_keyexpr("spread"),
                                  "50", "60"], stdout=subprocess.PIPE, text=True)
        assert probe.stdout.readline().strip() == "ready"
        pub = subprocess.run(marlguard("synth", "--connect", endpoint, "--episodes", "50", "--steps", "25",
                                       "--shards", "4", "--run", "t50", "--seed", "3"),
                             capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        out, _ = probe.communicate(timeout=60)
        assert probe.returncode == 0
    finally:
        assert stop(router) == 0  # Ctrl-C stops the router cleanly
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["ends"] == 50 and summary["begins"] == 50 and summary["truths"] == 50 * 25
    assert sorted(map(int, summary["steps"])) == list(range(50))
    for episode, ts in summary["steps"].items():
        assert ts == list(range(25)), f"episode {episode} arrived as {ts}"
    assert summary["rejects"] == {}


def test_publisher_waits_for_a_subscriber_then_loses_nothing_at_close(router):
    """The tail is the fragile part: the last records go out just before the publisher closes."""
    from marlguard.streams.transport.publish import RecordPublisher
    from marlguard.streams.transport.session import SessionSettings, session
    from marlguard.streams.transport.subscribe import RecordSubscriber
    from marlguard.tools.lab.synthetic import publish_episodes

    settings = SessionSettings(connect=[router])
    with session(settings) as s_sub, RecordSubscriber(s_sub, [keys.env_keyexpr("deception")], "t", "t") as sub:
        with session(settings) as s_pub, RecordPublisher(s_pub, "deception", "tail", 2) as pub:
            assert pub.wait_for_subscribers(5.0)
            sent = publish_episodes(pub, "deception", "tail", 4, 25, seed=9)
        got = 0
        while sub.get(timeout_s=2.0) is not None:
            got += 1
            if got == sent:
                break
    assert got == sent == 4 * (2 + 2 * 25)


def test_generator_can_wait_until_detectors_cover_every_shard(router):
    from marlguard.streams.transport import alive
    from marlguard.streams.transport.session import SessionSettings, session

    settings = SessionSettings(connect=[router])
    with session(settings) as gen, session(settings) as det:
        assert alive.wait_for_detectors(gen, "spread", 4, timeout_s=0.2) == {0, 1, 2, 3}
        w0 = alive.declare_detector(det, "w0", "spread", 4, keys.shards_of_worker(0, 2, 4))
        assert alive.wait_for_detectors(gen, "spread", 4, timeout_s=0.5) == {1, 3}
        w1 = alive.declare_detector(det, "w1", "spread", 4, keys.shards_of_worker(1, 2, 4))
        assert alive.wait_for_detectors(gen, "spread", 4, timeout_s=2.0) == set()
        assert alive.covered_shards(gen, "deception", 4) == set()  # other environment
        w0.undeclare()
        # the token's loss takes a moment to reach the router: ask until it shows (a busy machine is slow)
        deadline = time.monotonic() + 5.0
        while alive.covered_shards(gen, "spread", 4) != {1, 3} and time.monotonic() < deadline:
            time.sleep(0.05)
        assert alive.wait_for_detectors(gen, "spread", 4, timeout_s=0.5) == {0, 2}
        w1.undeclare()


def test_send_time_travels_in_the_attachment_not_the_payload(router):
    from marlguard.streams.codec.frame import encode
    from marlguard.streams.transport.publish import RecordPublisher
    from marlguard.streams.transport.session import SessionSettings, session
    from marlguard.streams.transport.subscribe import RecordSubscriber
    from marlguard.tools.lab.synthetic import synthetic_episode

    begin, _, _ = synthetic_episode("spread", "lat", 0, 0)
    settings = SessionSettings(connect=[router])
    with session(settings) as s1, session(settings) as s2, RecordSubscriber(s1, [keys.env_keyexpr()], "t", "t") as sub:
        with RecordPublisher(s2, "spread", "lat", 1) as pub:
            pub.wait_for_subscribers(5.0, kind="begin")
            before = time.time_ns()
            pub.publish(begin)
        got = sub.get(timeout_s=5.0)
    assert got.record == begin and before <= got.sent_ns <= got.received_ns
    assert encode(got.record) == encode(begin)  # nothing time-dependent in the payload


def test_sigterm_stops_a_publisher_cleanly(router):
    proc = subprocess.Popen(marlguard("synth", "--connect", router, "--episodes", "100000", "--rate", "200",
                                      "--wait", "0"), stderr=subprocess.PIPE, text=True)
    time.sleep(2.0)
    assert proc.poll() is None
    assert stop(proc, signal.SIGTERM) == 130
    assert "interrupted" in proc.stderr.read()


def test_a_slow_consumer_holds_the_publisher_back_without_losing_anything(router):
    from marlguard.streams.transport.publish import RecordPublisher
    from marlguard.streams.transport.session import SessionSettings, session
    from marlguard.streams.transport.subscribe import RecordSubscriber
    from marlguard.tools.lab.synthetic import publish_episodes

    settings = SessionSettings(connect=[router])
    with (session(settings) as s_sub, RecordSubscriber(s_sub, [keys.env_keyexpr()], "t", "t", max_pending=50) as sub,
          session(settings) as s_pub, RecordPublisher(s_pub, "spread", "slow", 1) as pub):
        assert pub.wait_for_subscribers(5.0)
        sent = publish_episodes(pub, "spread", "slow", 20, 25, seed=1)
        got, peak = 0, 0
        while got < sent:
            peak = max(peak, sub.pending())
            assert sub.get(timeout_s=5.0) is not None
            got += 1
    assert got == sent and peak <= 51


def test_a_remote_only_subscriber_leaves_out_its_own_sessions_puts_and_diagnostics_may_drop(router):
    """``allowed_origin`` REMOTE (the detector's subscription covers its own verdict keys): what this
    session puts never loops back; another session's puts arrive. Diagnostics are put with DROP at background
    priority, so a flood of rejects cannot hold up ingest."""
    import zenoh

    from marlguard.streams.transport.publish import RecordPublisher
    from marlguard.streams.transport.session import SessionSettings, session
    from marlguard.streams.transport.subscribe import RecordSubscriber
    from marlguard.tools.lab.synthetic import synthetic_episode

    settings = SessionSettings(connect=[router])
    own, _, _ = synthetic_episode("spread", "own", 0, 0)
    other, _, _ = synthetic_episode("spread", "other", 0, 0)
    with session(settings) as s1, session(settings) as s2, \
            RecordSubscriber(s1, [keys.env_keyexpr()], "t", "t", allowed_origin=zenoh.Locality.REMOTE) as sub:
        assert sub._diag.congestion_control == zenoh.CongestionControl.DROP
        assert sub._diag.priority == zenoh.Priority.BACKGROUND
        with RecordPublisher(s1, "spread", "own", 1) as mine, RecordPublisher(s2, "spread", "other", 1) as theirs:
            assert theirs.wait_for_subscribers(5.0, kind="begin")
            mine.publish(own)  # a local subscriber would have it before this call returns
            theirs.publish(other)
            got = sub.get(timeout_s=5.0)
        assert got is not None and got.record == other
        assert sub.get(timeout_s=0.5) is None
