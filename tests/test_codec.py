"""The codec: round trips of random valid records, and a clear error for each kind of bad record."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings

from marlguard.streams.codec.frame import HEADER, MAX_RECORD_SIZE, decode, encode
from marlguard.streams.errors import CodecError
from marlguard.streams.records import Step, Verdict
from tests.strategies import any_record, step_records


@settings(max_examples=300, deadline=None)
@given(any_record)
def test_round_trip_of_any_valid_record(record):
    assert decode(encode(record)) == record


@settings(max_examples=100, deadline=None)
@given(step_records(env="deception"))
def test_deception_steps_keep_their_uneven_observation_sizes(step):
    back = decode(encode(step))
    assert [o.shape[0] for o in back.obs] == [8, 10, 10]
    assert back.obs[1].dtype == np.float32 and back.rewards.dtype == np.float64


def spread_step(**over) -> Step:
    fields = dict(run="r1", episode=7, t=3, env="spread", obs=[np.zeros(18)] * 3, actions=np.full((3, 5), 0.2),
                  rewards=np.zeros(3), agent_pos=np.zeros((3, 2)), landmark_pos=np.zeros((3, 2)), target=-1)
    fields.update(over)
    return Step(**fields)


def reframe(body: bytes, kind: int = 2, version: int = 1) -> bytes:
    """A frame with a correct CRC around an arbitrary body: reaches the semantic checks."""
    head = HEADER.pack(b"MG", version, kind, len(body))
    return head + body + struct.pack("<I", zlib.crc32(body, zlib.crc32(head)))


def reason(data: bytes) -> str:
    with pytest.raises(CodecError) as info:
        decode(data)
    assert "\n" not in str(info.value)
    return info.value.reason


def test_each_bad_frame_says_what_is_wrong():
    good = encode(spread_step())
    assert reason(good[:-1]) == "truncated"
    assert reason(good[:5]) == "truncated"
    assert reason(b"XX" + good[2:]) == "magic"
    assert reason(good[:2] + bytes([9]) + good[3:]) == "version"
    assert reason(good[:3] + bytes([77]) + good[4:]) == "kind"
    flipped = bytearray(good)
    flipped[20] ^= 0x10
    assert reason(bytes(flipped)) == "crc"
    assert reason(good + b"\0") == "length"
    assert reason(b"\0" * (MAX_RECORD_SIZE + 1)) == "oversize"


def test_a_record_of_the_wrong_shape_is_rejected_even_with_a_valid_crc():
    body = encode(spread_step())[HEADER.size:-4]
    # env byte, run (u16 len + 2), episode u64, t u32, then n_agents
    at = 1 + 2 + 2 + 8 + 4
    wrong_agents = body[:at] + bytes([2]) + body[at + 1:]
    assert reason(reframe(wrong_agents)) == "agents"
    wrong_obs = body[: at + 1] + struct.pack("<H", 17) + body[at + 3:]
    assert reason(reframe(wrong_obs)) == "obs_size"
    assert reason(reframe(body + b"\0\0")) == "trailing"
    assert reason(reframe(body[:-3])) == "truncated"
    assert reason(reframe(b"\x09" + body[1:])) == "env"


def test_nan_inf_and_out_of_range_actions_are_rejected():
    body = bytearray(encode(spread_step())[HEADER.size:-4])
    at = 1 + 2 + 2 + 8 + 4 + 1 + 6 + 1 + 1  # first observation float
    body[at:at + 4] = struct.pack("<f", float("nan"))
    assert reason(reframe(bytes(body))) == "nonfinite"
    body[at:at + 4] = struct.pack("<f", float("inf"))
    assert reason(reframe(bytes(body))) == "nonfinite"
    with pytest.raises(CodecError, match="action_range"):
        encode(spread_step(actions=np.full((3, 5), 1.5)))
    with pytest.raises(CodecError, match="nonfinite"):
        encode(spread_step(rewards=[0.0, np.nan, 0.0]))
    with pytest.raises(CodecError, match="nonfinite"):
        encode(Verdict("r", 1, 0, {"ensemble": float("inf")}, True, "m"))


def test_encode_refuses_what_decode_would_reject():
    with pytest.raises(CodecError, match="obs_size"):
        encode(spread_step(obs=[np.zeros(17)] * 3))
    with pytest.raises(CodecError, match="target"):
        encode(spread_step(target=0))
    with pytest.raises(CodecError, match="run"):
        encode(spread_step(run="has/slash"))
    assert encode(Verdict("r", 1, 0, {f"m{i}": 0.0 for i in range(200)}, False, "x" * 1000, 0))  # fits
    with pytest.raises(CodecError, match="oversize"):
        encode(Verdict("r", 1, 0, {"x" * 1000 + str(i): 0.0 for i in range(70)}, False, "m"))


def test_decoded_arrays_are_read_only():
    back = decode(encode(spread_step()))
    with pytest.raises(ValueError):
        back.obs[0][0] = 1.0
