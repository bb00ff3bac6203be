"""Fuzzing the decoder: nothing but CodecError ever escapes, and no flipped bit decodes as valid."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marlguard.streams.codec.frame import MAGIC, decode, encode
from marlguard.streams.errors import CodecError
from tests.strategies import any_record


def decode_or_codec_error(data: bytes):
    try:
        return decode(data)
    except CodecError as err:
        assert err.reason and "\n" not in str(err)
        return None


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_raise_only_codec_errors(data):
    decode_or_codec_error(data)


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=400))
def test_random_bodies_behind_a_valid_header_raise_only_codec_errors(body):
    # A valid-looking header sends the fuzz past the frame checks into the field readers.
    import struct
    import zlib

    for kind in range(1, 9):
        head = struct.pack("<2sBBI", MAGIC, 1, kind, len(body))
        decode_or_codec_error(head + body + struct.pack("<I", zlib.crc32(body, zlib.crc32(head))))


@settings(max_examples=60, deadline=None)
@given(any_record)
def test_every_truncation_is_rejected(record):
    data = encode(record)
    for n in range(len(data)):
        with pytest.raises(CodecError):
            decode(data[:n])


@settings(max_examples=60, deadline=None)
@given(any_record, st.randoms(use_true_random=False))
def test_single_bit_flips_never_decode(record, rnd: random.Random):
    data = encode(record)
    bits = range(len(data) * 8)
    for bit in rnd.sample(bits, min(len(bits), 200)):
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(CodecError):
            decode(bytes(flipped))
