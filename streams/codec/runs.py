"""Runs of one-step messages decoded as one block: the subscriber's path for publishers that send one record
per message.

A publisher that sends each step as a message of its own (one frame per payload) costs the reader a full
frame-by-frame decode per step. When several such messages wait on one key, each exactly one step frame of
one length, their payloads laid end to end are a multi-frame message of uniform step frames, which
block.py decodes with whole-column checks (every header equal, each frame's CRC32, one environment and run,
shape fields, finite floats, actions in [0, 1], a valid target). Anything else returns None and the caller
decodes message by message, which names every error as before; the records are the ones frame-by-frame
decoding gives.
"""

from __future__ import annotations

from marlguard.streams.codec.block import decode_step_frames
from marlguard.streams.codec.frame import (
    HEADER,
    KIND_STEP,
    MAGIC,
    MAX_RECORD_SIZE,
    OVERHEAD,
    SUPPORTED_VERSIONS,
)
from marlguard.streams.records import Step


def join_single_steps(payloads: list[bytes]) -> list[Step] | None:
    """The step of each payload, in order, when every payload is one step frame of the same length
    (and all decode together); None otherwise."""
    if len(payloads) < 2:
        return None
    size = len(payloads[0])
    if size < OVERHEAD or size > MAX_RECORD_SIZE:
        return None
    magic, version, kind, body_len = HEADER.unpack_from(payloads[0], 0)
    if magic != MAGIC or kind != KIND_STEP or version not in SUPPORTED_VERSIONS or body_len + OVERHEAD != size:
        return None
    if any(len(p) != size for p in payloads):
        return None
    return decode_step_frames(b"".join(payloads), 0, len(payloads), size)
