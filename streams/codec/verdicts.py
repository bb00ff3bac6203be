"""Encoding a micro-batch of verdicts at once: the live detector's other hot path.

Verdicts of one run scored together share every string (run, model names, model set), so their frames
have one length and one layout: a template row holds the constant bytes and numpy writes the numeric
columns (episode, t, scores, flag, gap, attributed) for all rows at once; only the CRC32 is taken row by
row. The bytes equal those of encoding each Verdict alone (tests hold them equal), and the same checks
run first: a valid run id, finite scores, attributed agent in range.
"""

from __future__ import annotations

import zlib

import numpy as np

from marlguard.streams.codec import validate as v
from marlguard.streams.codec.frame import CRC, HEADER, KIND_VERDICT, MAGIC, MAX_RECORD_SIZE, SCHEMA_VERSION
from marlguard.streams.codec.wire import Writer
from marlguard.streams.errors import CodecError
from marlguard.streams.records import NO_AGENT

_MAX_AGENTS = v.MAX_AGENTS


def encode_verdict_frames(run: str, episode, t, scores: dict[str, np.ndarray], flag, model_set: str, gap,
                          attributed) -> np.ndarray:
    """(n, frame_len) uint8: row k is the frame of verdict k of the batch (each array has n entries)."""
    episode, t, gap = (np.asarray(a, np.int64) for a in (episode, t, gap))
    flag, attributed = np.asarray(flag, bool), np.asarray(attributed, np.int64)
    n = len(episode)
    _check(run, scores, attributed, n)
    if n and (episode.min() < 0 or t.min() < 0 or t.max() >= 2**32 or gap.min() < 0 or gap.max() >= 2**32):
        raise CodecError("field", "verdict episode, t or gap outside its unsigned range")
    names = list(scores)
    layout, cols = _layout(run, names, model_set)
    frame_len = len(layout) + CRC.size
    if frame_len > MAX_RECORD_SIZE:
        raise CodecError("oversize", f"verdict record of {frame_len} bytes exceeds {MAX_RECORD_SIZE}")
    out = np.empty((n, frame_len), np.uint8)
    out[:, : len(layout)] = np.frombuffer(layout, np.uint8)
    _put(out, cols["episode"], episode, "<u8")
    _put(out, cols["t"], t, "<u4")
    for name, at in zip(names, cols["scores"], strict=True):
        _put(out, at, np.asarray(scores[name], np.float64), "<f8")
    out[:, cols["flag"]] = flag
    _put(out, cols["gap"], gap, "<u4")
    out[:, cols["attributed"]] = attributed.astype(np.int8).view(np.uint8)
    body_end = len(layout)
    crc = np.fromiter((zlib.crc32(row[:body_end]) for row in out), np.uint32, n)
    out[:, body_end:] = crc.astype("<u4").view(np.uint8).reshape(n, CRC.size)
    return out


def _check(run: str, scores: dict[str, np.ndarray], attributed: np.ndarray, n: int) -> None:
    v.check_run(run, "verdict")
    if len(scores) > 255:
        raise CodecError("field", f"{len(scores)} named values, the limit is 255")
    for name, values in scores.items():
        values = np.asarray(values, np.float64)
        if values.shape != (n,):
            raise CodecError("field", f"verdict scores {name!r} hold {values.shape}, expected ({n},)")
        if not np.isfinite(values).all():
            raise CodecError("nonfinite", f"verdict.scores[{name}] holds NaN or inf")
    if n and (attributed.min() < NO_AGENT or attributed.max() >= _MAX_AGENTS):
        raise CodecError("field", f"verdict.attributed outside -1..{_MAX_AGENTS - 1}")


def _layout(run: str, names: list[str], model_set: str) -> tuple[bytes, dict]:
    """The header and body of a verdict with zeros where the numbers go, and where each number goes."""
    w, cols = Writer(), {"scores": []}

    def at() -> int:
        return HEADER.size + sum(len(p) for p in w.parts)

    w.string(run)
    cols["episode"] = at()
    w.u64(0)
    cols["t"] = at()
    w.u32(0)
    w.u8(len(names))
    for name in names:
        w.string(name)
        cols["scores"].append(at())
        w.f64(0.0)
    cols["flag"] = at()
    w.u8(0)
    w.string(model_set)
    cols["gap"] = at()
    w.u32(0)
    cols["attributed"] = at()
    w.i8(0)
    body = w.body()
    return HEADER.pack(MAGIC, SCHEMA_VERSION, KIND_VERDICT, len(body)) + body, cols


def _put(out: np.ndarray, at: int, values: np.ndarray, dtype: str) -> None:
    size = np.dtype(dtype).itemsize
    out[:, at : at + size] = values.astype(dtype).view(np.uint8).reshape(len(values), size)

