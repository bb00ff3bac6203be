"""One-step messages queued on one key are decoded as one block (codec/runs.py): the same records as
message-by-message decoding, and a bad message among them is still rejected alone, under its reason."""

from __future__ import annotations

import time

import numpy as np

from marlguard.streams.codec.frame import decode, encode
from marlguard.streams.codec.runs import join_single_steps
from marlguard.streams.records import Step
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from marlguard.tools.lab.synthetic import synthetic_episode


def _frames(n: int = 40) -> list[bytes]:
    steps = [pair[0] for e in range(n // 8) for pair in synthetic_episode("spread", "j1", e, 8)[1]]
    return [encode(s) for s in steps[:n]]


def _same(a: Step, b: Step) -> bool:
    return ((a.run, a.episode, a.t, a.target) == (b.run, b.episode, b.t, b.target)
            and np.array_equal(a.float_block(), b.float_block()) and np.array_equal(a.rewards, b.rewards)
            and np.array_equal(a.agent_pos, b.agent_pos) and np.array_equal(a.landmark_pos, b.landmark_pos))


def test_joined_steps_equal_one_by_one_and_refuse_irregular_runs():
    frames = _frames()
    joined = join_single_steps(frames)
    assert joined is not None and all(_same(j, decode(f)) for j, f in zip(joined, frames, strict=True))
    bad = bytearray(frames[5])
    bad[-1] ^= 1  # its CRC fails
    assert join_single_steps([*frames[:5], bytes(bad), *frames[6:]]) is None
    assert join_single_steps([frames[0] + frames[1], frames[2] + frames[3]]) is None  # not one frame each
    assert join_single_steps(frames[:1]) is None


def _read_all(sub: RecordSubscriber, n: int) -> list:
    deadline = time.monotonic() + 10.0
    while sub.pending() < n and time.monotonic() < deadline:  # every message queued before any is read
        time.sleep(0.01)
    out = []
    while (got := sub.get_batch(timeout_s=0.5)):
        out += got
    return out


def test_subscriber_joins_queued_one_step_messages_and_rejects_a_bad_one_alone(router):
    frames = _frames()
    payloads = [*frames[:7], frames[7][:-1], *frames[8:]]  # one cut short: the runs on either side join
    key = keys.stream_key("spread", 0, "j1", "step")
    with session(SessionSettings(connect=[router])) as sess, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread")], "test", "joined", join_steps=True) as joined, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread")], "test", "each", join_steps=False) as each:
        pub = sess.declare_publisher(key)
        time.sleep(0.5)
        for p in payloads:
            pub.put(p)
        got_joined, got_each = _read_all(joined, len(payloads)), _read_all(each, len(payloads))
    assert len(got_each) == len(payloads) - 1 and each.rejects == {"truncated": 1}
    assert joined.rejects == each.rejects and len(got_joined) == len(got_each)
    assert all(_same(a.record, b.record) and a.key == b.key for a, b in zip(got_joined, got_each, strict=True))
