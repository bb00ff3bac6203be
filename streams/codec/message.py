"""Messages: one Zenoh payload carries one or more record frames back to back (streams/SCHEMA.md, "Messages").

Per-message costs (a Zenoh put, a callback, a GIL hand-over) dwarfed the codec's per-record cost, so a
publisher that has many records for one key at once (every episode's step t of a batch of worlds, every
verdict of a micro-batch) sends them as one message. Every frame keeps its own header and CRC: a frame
whose CRC holds but whose content breaks a rule is rejected alone and reading goes on; when a frame's CRC
fails (or its header cannot be read) its length cannot be trusted either, so the rest of the message goes
with it, as one error that says how many bytes were left unread.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from marlguard.streams.codec.block import decode_step_frames
from marlguard.streams.codec.frame import HEADER, KIND_STEP, MAGIC, MAX_RECORD_SIZE, OVERHEAD, decode, encode
from marlguard.streams.errors import CodecError
from marlguard.streams.records import Record

MAX_MESSAGE_SIZE = 1 << 20
"""Largest payload a subscriber reads; larger ones are rejected unread (reason ``oversize``)."""
UNTRUSTED_BOUNDARY = frozenset({"version", "kind", "length", "crc"})
"""Reasons that leave a frame's own length in doubt (its CRC did not vouch for it): reading stops there."""
MESSAGE_TARGET = 60_000
"""Publishers close a message before it would pass this many bytes (about 130 spread step frames)."""


def iter_message(payload: bytes | bytearray | memoryview) -> Iterator[Record | CodecError]:
    """Every frame of ``payload`` in order: its record, or the CodecError that rejects it."""
    data = bytes(payload)
    n = len(data)
    if n > MAX_MESSAGE_SIZE:
        yield CodecError("oversize", f"payload of {n} bytes exceeds the message limit of {MAX_MESSAGE_SIZE}")
        return
    if n == 0:
        yield CodecError("truncated", "empty payload")
        return
    fast = _uniform_steps(data)
    if fast is not None:
        yield from fast
        return
    pos, index = 0, 0
    while pos < n:
        end = _frame_end(data, pos)
        if end is None:  # framing lost: say why the rest cannot be read, once, and stop
            yield _lost(data, pos, index)
            return
        try:
            yield decode(data[pos:end])
        except CodecError as err:
            if err.reason in UNTRUSTED_BOUNDARY and end < n:  # its length may be what is wrong: stop here
                yield _at(err, index, pos, f"; the last {n - end} bytes of the message are unread")
                return
            yield _at(err, index, pos) if index or end < n else err
        pos, index = end, index + 1


def decode_message(payload: bytes | bytearray | memoryview) -> list[Record]:
    """Every record of a message; the first CodecError if any frame does not decode (strict readers)."""
    out = []
    for item in iter_message(payload):
        if isinstance(item, CodecError):
            raise item
        out.append(item)
    return out


def encode_messages(records: Iterable[Record], target: int = MESSAGE_TARGET) -> list[bytes]:
    """The frames of ``records``, in order, packed into as few messages of at most ``target`` bytes as fit
    (a frame larger than ``target`` travels alone)."""
    out, parts, size = [], [], 0
    for record in records:
        frame = encode(record)
        if parts and size + len(frame) > target:
            out.append(b"".join(parts))
            parts, size = [], 0
        parts.append(frame)
        size += len(frame)
    if parts:
        out.append(b"".join(parts))
    return out


def _uniform_steps(data: bytes) -> list[Record] | None:
    """The records of a message of equal-length step frames, decoded together; None for anything else."""
    if len(data) < 2 * OVERHEAD:
        return None
    magic, _, kind, body_len = HEADER.unpack_from(data, 0)
    frame_len = body_len + OVERHEAD
    if magic != MAGIC or kind != KIND_STEP or frame_len > MAX_RECORD_SIZE or len(data) % frame_len:
        return None
    return decode_step_frames(data, 0, len(data) // frame_len, frame_len)


def _frame_end(data: bytes, pos: int) -> int | None:
    """Where the frame at ``pos`` ends, or None when its header cannot be trusted to say."""
    if len(data) - pos < OVERHEAD:
        return None
    magic, _, _, body_len = HEADER.unpack_from(data, pos)
    end = pos + body_len + OVERHEAD
    if magic != MAGIC or body_len + OVERHEAD > MAX_RECORD_SIZE or end > len(data):
        return None
    return end


def _lost(data: bytes, pos: int, index: int) -> CodecError:
    try:
        decode(data[pos:])  # the single-frame reader names the precise reason
        err = CodecError("length", "frame boundary lost")
    except CodecError as e:
        err = e
    return _at(err, index, pos, f"; the last {len(data) - pos} bytes of the message are unread") if index else err


def _at(err: CodecError, index: int, pos: int, tail: str = "") -> CodecError:
    detail = str(err).removeprefix(f"{err.reason}: ")
    return CodecError(err.reason, f"frame {index} (byte {pos}) of the message: {detail}{tail}")


__all__ = ["MAX_MESSAGE_SIZE", "MESSAGE_TARGET", "decode_message", "encode_messages", "iter_message"]
