"""Hostile payloads: what a client that does not play by the schema puts on a stream key.

Each maker returns ``(reason, payload)``: the reason the detector must count it under. Crafted records get
a correct frame and CRC, so they reach the semantic checks a mere bit flip never would.
"""

from __future__ import annotations

import random
import struct
import zlib

from marlguard.streams.codec.frame import (
    CRC,
    HEADER,
    KIND_STEP,
    MAGIC,
    MAX_RECORD_SIZE,
    SCHEMA_VERSION,
    encode,
)
from marlguard.streams.codec.step import LAYOUT_OF


def frame(body: bytes, version: int = SCHEMA_VERSION, kind: int = KIND_STEP) -> bytes:
    head = HEADER.pack(MAGIC, version, kind, len(body))
    return head + body + CRC.pack(zlib.crc32(body, zlib.crc32(head)))


def _body(step) -> bytes:
    return encode(step)[HEADER.size : -CRC.size]


def _f32_at(step) -> int:
    """Offset of the float32 block in a step body (observations, then actions)."""
    lay = LAYOUT_OF[step.env]
    return len(_body(step)) - 8 * lay.n_f64 - 4 * lay.n_f32


def _patch(body: bytes, at: int, raw: bytes) -> bytes:
    return body[:at] + raw + body[at + len(raw):]


def crafted(step) -> list[tuple[str, bytes]]:
    """Records with a valid frame whose content breaks one rule each."""
    lay, body, at = LAYOUT_OF[step.env], _body(step), _f32_at(step)
    actions_at = at + 4 * lay.obs_cuts[-1]
    fixed_at = at - lay.fixed.size
    return [
        ("version", frame(body, version=SCHEMA_VERSION + 1)),
        ("version", frame(body, version=0)),
        ("kind", frame(body, kind=99)),
        ("agents", _patch_frame(body, fixed_at + 12, struct.pack("<B", lay.spec.n_agents + 1))),
        ("agents", _patch_frame(body, fixed_at + 12, struct.pack("<B", 0))),
        ("nonfinite", _patch_frame(body, at, struct.pack("<f", float("nan")))),
        ("nonfinite", _patch_frame(body, at + 8, struct.pack("<f", float("inf")))),
        ("nonfinite", _patch_frame(body, at + 4 * lay.n_f32, struct.pack("<d", float("-inf")))),  # a reward
        ("action_range", _patch_frame(body, actions_at, struct.pack("<f", 1.5))),
        ("action_range", _patch_frame(body, actions_at + 4, struct.pack("<f", -0.25))),
        ("trailing", frame(body + b"\0")),
        ("version", b"MG" + bytes(MAX_RECORD_SIZE)),  # a version-0 header, then nothing a reader trusts
        ("oversize", bytes(4 * MAX_RECORD_SIZE)),
    ]


def _patch_frame(body: bytes, at: int, raw: bytes) -> bytes:
    return frame(_patch(body, at, raw))


def garbled(step, rnd: random.Random, n: int) -> list[tuple[str | None, bytes]]:
    """Random bytes, truncations and single bit flips of a valid step (reason decided by the codec)."""
    good = encode(step)
    out: list[tuple[str | None, bytes]] = []
    for k in range(n):
        choice = k % 3
        if choice == 0:
            out.append((None, rnd.randbytes(rnd.randrange(0, 600))))
        elif choice == 1:
            out.append((None, good[: rnd.randrange(0, len(good))]))
        else:
            flipped = bytearray(good)
            bit = rnd.randrange(8 * len(good))
            flipped[bit // 8] ^= 1 << (bit % 8)
            out.append((None, bytes(flipped)))
    return out
