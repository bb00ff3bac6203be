"""Three processes on loopback: `marlguard router`, a publisher and a subscriber."""

from __future__ import annotations

import json
import subprocess
import sys

from marlguard.streams import keys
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
    from marlguard.streams.publish import RecordPublisher
    from marlguard.streams.session import SessionSettings, session
    from marlguard.streams.subscribe import RecordSubscriber
    from marlguard.tools.synthetic import publish_episodes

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
