"""Messages of many frames: the batch decoders and encoders give exactly the frame-by-frame records and bytes,
and a bad frame costs only itself (or, when framing is lost, the rest of its message, reported once)."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from marlguard.streams.codec.frame import decode, encode
from marlguard.streams.codec.message import MAX_MESSAGE_SIZE, decode_message, encode_messages, iter_message
from marlguard.streams.codec.verdicts import encode_verdict_frames
from marlguard.streams.errors import CodecError
from marlguard.streams.records import Verdict
from marlguard.tools.lab.synthetic import synthetic_episode


def _steps(env: str, episodes: int = 12) -> list:
    return [pair[0] for e in range(episodes) for pair in synthetic_episode(env, "msg-run", e, 100 + e)[1]]


@pytest.mark.parametrize("env", ["spread", "deception"])
def test_many_step_frames_decode_as_one_by_one(env):
    steps = _steps(env)
    messages = encode_messages(steps)
    assert len(messages) > 1 and all(len(m) <= 60_000 for m in messages)
    got = [r for m in messages for r in decode_message(m)]
    assert got == [decode(encode(s)) for s in steps]
    for r in got:  # the detector's feature row is the wire's float block
        np.testing.assert_array_equal(r.float_block(), np.concatenate([*r.obs, r.actions.reshape(-1)]))


def test_mixed_kinds_in_one_message_decode_in_order():
    begin, pairs, end = synthetic_episode("spread", "msg-run", 3, 9)
    records = [begin, *[r for pair in pairs for r in pair], end]
    payload = b"".join(encode(r) for r in records)
    assert decode_message(payload) == records


def test_a_flipped_bit_rejects_its_frame_and_the_rest_once():
    """A failed CRC cannot vouch for the frame's own length, so reading stops there, saying what was lost."""
    steps = _steps("spread", 2)
    payload = bytearray(encode_messages(steps)[0])
    frame = len(encode(steps[0]))
    payload[3 * frame + 40] ^= 0x10  # inside frame 3's body
    items = list(iter_message(bytes(payload)))
    assert items[:3] == steps[:3] and len(items) == 4
    assert items[3].reason == "crc" and "frame 3" in str(items[3]) and "unread" in str(items[3])


def test_lost_framing_rejects_the_rest_once_and_says_so():
    steps = _steps("spread", 1)
    frame = len(encode(steps[0]))
    payload = b"".join(encode(s) for s in steps[:5]) + b"garbage!" * 20
    items = list(iter_message(payload))
    assert items[:5] == steps[:5]
    assert len(items) == 6 and items[5].reason == "magic" and "unread" in str(items[5])
    assert list(iter_message(payload[: 2 * frame + 7]))[-1].reason == "truncated"


def test_oversize_and_empty_messages_are_rejected_unread():
    assert [e.reason for e in iter_message(b"")] == ["truncated"]
    assert [e.reason for e in iter_message(b"MG" + bytes(MAX_MESSAGE_SIZE))] == ["oversize"]


def _with_nan_observation(frame: bytes) -> bytes:
    """The frame with its last observation float set to NaN and a CRC that matches again."""
    body_end = len(frame) - 4
    raw = bytearray(frame)
    at = 8 + 1 + 2 + len("msg-run") + 8 + 4 + 1 + 2 * 3 + 1 + 1 + 4 * 17  # spread: obs_0[17]
    raw[at : at + 4] = np.float32(np.nan).tobytes()
    raw[body_end:] = zlib.crc32(bytes(raw[:body_end])).to_bytes(4, "little")
    return bytes(raw)


def test_irregular_step_messages_fall_back_to_precise_errors():
    steps = _steps("spread", 1)[:6]
    frames = [encode(s) for s in steps]
    frames[2] = _with_nan_observation(frames[2])
    items = list(iter_message(b"".join(frames)))
    assert isinstance(items[2], CodecError) and items[2].reason == "nonfinite" and "frame 2" in str(items[2])
    assert [i for k, i in enumerate(items) if k != 2] == [s for k, s in enumerate(steps) if k != 2]


def test_verdict_frames_equal_one_by_one_encoding():
    rng = np.random.default_rng(3)
    n = 300
    episode, t = rng.integers(0, 10**9, n), rng.integers(0, 50, n)
    scores = {"ensemble": rng.normal(size=n), "binary_lstm": rng.random(n)}
    flag = rng.random(n) < 0.3
    gap, attributed = rng.integers(0, 4, n), np.where(flag, rng.integers(0, 3, n), -1)
    frames = encode_verdict_frames("run-7", episode, t, scores, flag, "0123abcd", gap, attributed)
    for k in range(n):
        v = Verdict("run-7", int(episode[k]), int(t[k]), {m: float(s[k]) for m, s in scores.items()}, bool(flag[k]),
                    "0123abcd", int(gap[k]), int(attributed[k]))
        assert bytes(frames[k]) == encode(v)
    assert decode_message(frames.tobytes())[5].scores["binary_lstm"] == scores["binary_lstm"][5]


@pytest.mark.parametrize("change", ["nan", "run", "attributed"])
def test_verdict_frames_refuse_what_a_decoder_would(change):
    n = 4
    scores = {"ensemble": np.zeros(n)}
    run, attributed = "run-1", np.full(n, -1)
    if change == "nan":
        scores["ensemble"][2] = np.nan
    elif change == "run":
        run = "bad run/id"
    else:
        attributed[1] = 99
    with pytest.raises(CodecError):
        encode_verdict_frames(run, np.arange(n), np.arange(n), scores, np.zeros(n, bool), "m", np.zeros(n), attributed)
