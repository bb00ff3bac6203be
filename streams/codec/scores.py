"""The scores body (kind 8, the detector's full lane) and how a block of rows is split into records.

Body: ``run str | model_set str | n_models u8 | n_models x model str | n_rows u16 | episode n_rows x u64 |
t n_rows x u32 | scores n_models x n_rows x f64 (model 0's column first) | time_ns u64`` (SCHEMA.md, "Bodies").
Columns, not rows: each is written and read in one numpy call, so a record of hundreds of rows costs about
what one verdict does. A block larger than one record allows is split by rows (:func:`split_scores`).
"""

from __future__ import annotations

import numpy as np

from marlguard.streams.codec import validate as v
from marlguard.streams.codec.wire import Reader, Writer
from marlguard.streams.errors import CodecError
from marlguard.streams.records import Scores

MAX_ROWS = 65535
"""Most rows one scores record holds (``n_rows`` is a u16)."""
_FRAME = 12  # header and CRC of a frame (frame.py's OVERHEAD)


def write_scores(w: Writer, r: Scores) -> None:
    v.check_scores(r)
    w.string(r.run)
    w.string(r.model_set)
    w.u8(len(r.scores))
    for name in r.scores:
        w.string(name)
    w.u16(r.n_rows)
    w.array(r.episode, "<u8")
    w.array(r.t, "<u4")
    for values in r.scores.values():
        w.array(values, "<f8")
    w.u64(r.time_ns)


def read_scores(rd: Reader) -> Scores:
    run, model_set = rd.string("run"), rd.string("model_set")
    names = [rd.string(f"models[{i}]") for i in range(rd.u8("n_models"))]
    n = rd.u16("n_rows")
    episode, t = rd.array("<u8", n, "episode"), rd.array("<u4", n, "t")
    if len(set(names)) != len(names):
        raise CodecError("field", "scores names a model twice")
    if n and int(episode.max()) >= 2**63:
        raise CodecError("field", "scores.episode beyond 2**63 - 1")
    columns = {name: rd.array("<f8", n, f"scores[{name}]") for name in names}
    rec = Scores(run, model_set, episode.astype(np.int64), t.astype(np.int64), columns, rd.u64("time_ns"))
    v.check_scores(rec)
    return rec


def row_bytes(n_models: int) -> int:
    """Bytes one row adds to a scores record: episode, t and a score per model."""
    return 8 + 4 + 8 * n_models


def fixed_bytes(run: str, model_set: str, names) -> int:
    """Bytes of a scores frame with no rows: header, strings, counts, time and CRC."""
    strings = sum(2 + len(s.encode()) for s in (run, model_set, *names))
    return _FRAME + strings + 1 + 2 + 8


def rows_per_record(run: str, model_set: str, names, budget: int) -> int:
    """Most rows a scores frame of at most ``budget`` bytes holds (at least 1, at most MAX_ROWS)."""
    room = (budget - fixed_bytes(run, model_set, names)) // row_bytes(len(names))
    return max(1, min(MAX_ROWS, room))


def split_scores(run: str, model_set: str, episode, t, scores: dict[str, np.ndarray], time_ns: int,
                 budget: int) -> list[Scores]:
    """The rows as scores records of at most ``budget`` bytes each, in row order."""
    episode, t = np.asarray(episode, np.int64), np.asarray(t, np.int64)
    step = rows_per_record(run, model_set, list(scores), budget)
    return [Scores(run, model_set, episode[k : k + step], t[k : k + step],
                   {name: values[k : k + step] for name, values in scores.items()}, time_ns)
            for k in range(0, len(episode), step)]
