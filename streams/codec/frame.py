"""The binary codec of marlguard records (layout in streams/SCHEMA.md).

Frame: ``magic "MG" | version u8 | kind u8 | body_len u32 | body | crc32 u32``, little-endian, the CRC32
(zlib polynomial) taken over every byte before it. :func:`decode` of any bytes returns a valid record or
raises :class:`CodecError`; nothing else escapes. Writers frame every record as version 2; readers read
versions 1 and 2, which differ only in begin's body (version 2 adds the execution mode; a version-1 begin
decodes with ``execution`` None).
"""

from __future__ import annotations

import struct
import zlib

from marlguard.streams.codec import validate as v
from marlguard.streams.codec.scores import read_scores, write_scores
from marlguard.streams.codec.step import read_step, write_step
from marlguard.streams.codec.wire import Reader, Writer
from marlguard.streams.errors import CodecError
from marlguard.streams.records import (
    EXECUTIONS,
    Alarm,
    Begin,
    Diagnostic,
    End,
    Record,
    Scores,
    Step,
    Truth,
    Verdict,
)

MAGIC = b"MG"
SCHEMA_VERSION = 2
"""The version writers frame every record with."""
SUPPORTED_VERSIONS = (1, 2)
MAX_RECORD_SIZE = 65536
"""Largest frame, header and CRC included, that encode writes and decode accepts."""
HEADER = struct.Struct("<2sBBI")
CRC = struct.Struct("<I")
OVERHEAD = HEADER.size + CRC.size

KIND_BEGIN, KIND_STEP, KIND_TRUTH, KIND_END, KIND_VERDICT, KIND_DIAG, KIND_ALARM, KIND_SCORES = 1, 2, 3, 4, 5, 6, 7, 8
KIND_NAMES = {1: "begin", 2: "step", 3: "truth", 4: "end", 5: "verdict", 6: "diag", 7: "alarm", 8: "scores"}
"""Kinds 7 (alarm) and 8 (scores) came after version 2 without changing it (SCHEMA.md, "Versioning rules",
rule 3)."""
_F32, _F64 = "<f4", "<f8"


# ---- begin, truth, end, verdict, diagnostic -------------------------------------------------------

def _write_begin(w: Writer, r: Begin, version: int = SCHEMA_VERSION) -> None:
    v.check_begin(r)
    if version >= 2 and r.execution is None:
        raise CodecError("field", "begin.execution is not set; a version-2 begin says soft or sampled")
    if version < 2 and r.execution is not None:
        raise CodecError("field", f"begin.execution {r.execution!r} cannot be written in version {version}")
    w.string(r.run)
    w.u64(r.episode)
    w.u8(v.ENVS[r.env].code)
    w.u8(len(r.agents))
    for name, role, size in zip(r.agents, r.roles, r.obs_sizes, strict=True):
        w.string(name)
        w.u8(role)
        w.u16(size)
    w.parts.append(bytes.fromhex(r.team_id))
    w.u64(r.seed)
    w.u16(r.n_shards)
    w.u32(r.episode_len)
    if version >= 2:
        w.u8(EXECUTIONS.index(r.execution))


def _read_begin(rd: Reader, version: int = SCHEMA_VERSION) -> Begin:
    run, episode, code = rd.string("run"), rd.u64("episode"), rd.u8("env")
    spec = v.spec_by_code(code, "begin")
    n = rd.u8("n_agents")
    if n != spec.n_agents:
        raise CodecError("agents", f"begin has {n} agents, {spec.name} has {spec.n_agents}")
    agents, roles, sizes = [], [], []
    for i in range(n):
        agents.append(rd.string(f"agent[{i}].name"))
        roles.append(rd.u8(f"agent[{i}].role"))
        sizes.append(rd.u16(f"agent[{i}].obs_size"))
    team = rd.data[rd._take(32, "team_id") : rd.pos].hex()
    seed, n_shards, episode_len = rd.u64("seed"), rd.u16("n_shards"), rd.u32("episode_len")
    execution = None
    if version >= 2:
        code = rd.u8("execution")
        if code >= len(EXECUTIONS):
            raise CodecError("field", f"begin.execution code {code} is not one of 0..{len(EXECUTIONS) - 1}")
        execution = EXECUTIONS[code]
    rec = Begin(run, episode, spec.name, tuple(agents), tuple(roles), tuple(sizes), team, seed, n_shards,
                episode_len, execution)
    v.check_begin(rec)
    return rec


def _write_truth(w: Writer, r: Truth) -> None:
    v.check_truth(r)
    w.string(r.run)
    w.u64(r.episode)
    w.u32(r.t)
    w.u8(int(r.overridden))
    w.i8(r.compromised)
    w.string(r.attack)
    w.u8(v.SETTINGS.index(r.setting))
    w.f64(r.rate)


def _read_truth(rd: Reader) -> Truth:
    run, episode, t = rd.string("run"), rd.u64("episode"), rd.u32("t")
    overridden = _read_bool(rd, "overridden")
    compromised, attack, setting = rd.i8("compromised"), rd.string("attack"), rd.u8("setting")
    if setting >= len(v.SETTINGS):
        raise CodecError("field", f"truth.setting code {setting} is not one of 0..{len(v.SETTINGS) - 1}")
    rec = Truth(run, episode, t, overridden, compromised, attack, v.SETTINGS[setting], rd.f64("rate"))
    v.check_truth(rec)
    return rec


def _write_end(w: Writer, r: End) -> None:
    v.check_end(r)
    w.string(r.run)
    w.u64(r.episode)
    w.u8(v.ENVS[r.env].code)
    w.u32(r.n_steps)
    w.f64(r.team_return)
    w.u8(len(r.agent_returns))
    for x in r.agent_returns:
        w.f64(x)
    _write_named(w, r.metrics)
    w.f64(r.attack_rate)
    w.array(r.final_agent_pos, "<f8")
    w.array(r.final_landmark_pos, "<f8")


def _read_end(rd: Reader) -> End:
    run, episode, code = rd.string("run"), rd.u64("episode"), rd.u8("env")
    spec = v.spec_by_code(code, "end")
    n_steps, team_return = rd.u32("n_steps"), rd.f64("team_return")
    returns = tuple(rd.f64(f"agent_returns[{i}]") for i in range(rd.u8("n_agents")))
    named, rate = _read_named(rd, "metrics"), rd.f64("attack_rate")
    final_agents = rd.array("<f8", 2 * spec.n_agents, "final_agent_pos").reshape(-1, 2)
    final_landmarks = rd.array("<f8", 2 * spec.n_landmarks, "final_landmark_pos").reshape(-1, 2)
    rec = End(run, episode, spec.name, n_steps, team_return, returns, named, rate, final_agents, final_landmarks)
    v.check_end(rec)
    return rec


def _write_verdict(w: Writer, r: Verdict) -> None:
    v.check_verdict(r)
    w.string(r.run)
    w.u64(r.episode)
    w.u32(r.t)
    _write_named(w, r.scores)
    w.u8(int(r.flag))
    w.string(r.model_set)
    w.u32(r.gap)
    w.i8(r.attributed)


def _read_verdict(rd: Reader) -> Verdict:
    run, episode, t = rd.string("run"), rd.u64("episode"), rd.u32("t")
    scores = _read_named(rd, "scores")
    rec = Verdict(run, episode, t, scores, _read_bool(rd, "flag"), rd.string("model_set"), rd.u32("gap"),
                  rd.i8("attributed"))
    v.check_verdict(rec)
    return rec


def _write_alarm(w: Writer, r: Alarm) -> None:
    v.check_alarm(r)
    w.string(r.run)
    w.u64(r.episode)
    w.u32(r.t)
    w.string(r.model)
    w.string(r.statistic)
    w.f64(r.value)
    w.f64(r.threshold)
    w.i8(r.attributed)
    w.string(r.model_set)
    w.u64(r.time_ns)


def _read_alarm(rd: Reader) -> Alarm:
    run, episode, t = rd.string("run"), rd.u64("episode"), rd.u32("t")
    model, statistic = rd.string("model"), rd.string("statistic")
    value, threshold, attributed = rd.f64("value"), rd.f64("threshold"), rd.i8("attributed")
    rec = Alarm(run, episode, t, model, statistic, value, threshold, attributed, rd.string("model_set"),
                rd.u64("time_ns"))
    v.check_alarm(rec)
    return rec


def _write_diag(w: Writer, r: Diagnostic) -> None:
    for s in (r.component, r.instance, r.kind, r.reason, r.key, r.message):
        w.string(s)
    w.u64(r.count)
    w.u64(r.time_ns)


def _read_diag(rd: Reader) -> Diagnostic:
    names = ("component", "instance", "kind", "reason", "key", "message")
    strings = [rd.string(n) for n in names]
    return Diagnostic(*strings, count=rd.u64("count"), time_ns=rd.u64("time_ns"))


def _write_named(w: Writer, values: dict[str, float]) -> None:
    if len(values) > 255:
        raise CodecError("field", f"{len(values)} named values, the limit is 255")
    w.u8(len(values))
    for name, x in values.items():
        w.string(name)
        w.f64(float(x))


def _read_named(rd: Reader, what: str) -> dict[str, float]:
    out = {}
    for i in range(rd.u8(f"{what}.count")):
        name = rd.string(f"{what}[{i}].name")
        if name in out:
            raise CodecError("field", f"{rd.what}.{what} names {name!r} twice")
        out[name] = rd.f64(f"{what}[{name}]")
    return out


def _read_bool(rd: Reader, field: str) -> bool:
    b = rd.u8(field)
    if b > 1:
        raise CodecError("field", f"{rd.what}.{field} is {b}, a flag is 0 or 1")
    return bool(b)


# ---- framing ---------------------------------------------------------------------------------------

_WRITERS = {Begin: (KIND_BEGIN, _write_begin), Step: (KIND_STEP, write_step), Truth: (KIND_TRUTH, _write_truth),
            End: (KIND_END, _write_end), Verdict: (KIND_VERDICT, _write_verdict), Diagnostic: (KIND_DIAG, _write_diag),
            Alarm: (KIND_ALARM, _write_alarm), Scores: (KIND_SCORES, write_scores)}
_READERS = {KIND_BEGIN: _read_begin, KIND_STEP: read_step, KIND_TRUTH: _read_truth, KIND_END: _read_end,
            KIND_VERDICT: _read_verdict, KIND_DIAG: _read_diag, KIND_ALARM: _read_alarm, KIND_SCORES: read_scores}


def encode(record: Record, version: int = SCHEMA_VERSION) -> bytes:
    """The frame of ``record`` in schema ``version`` (writers use the default; version 1 is for golden
    vectors and tests of old readers); raises CodecError for a record that decode would reject."""
    try:
        kind, write = _WRITERS[type(record)]
    except KeyError:
        raise CodecError("kind", f"cannot encode a {type(record).__name__}") from None
    if version not in SUPPORTED_VERSIONS:
        raise CodecError("version", f"cannot write schema version {version}; this writer speaks {SUPPORTED_VERSIONS}")
    w = Writer()
    try:
        if kind == KIND_BEGIN:
            _write_begin(w, record, version)
        else:
            write(w, record)
    except (struct.error, OverflowError, TypeError, ValueError) as err:
        if isinstance(err, CodecError):
            raise
        raise CodecError("field", f"{KIND_NAMES[kind]}: {err}") from None
    body = w.body()
    if len(body) + OVERHEAD > MAX_RECORD_SIZE:
        raise CodecError("oversize", f"{KIND_NAMES[kind]} record of {len(body) + OVERHEAD} bytes exceeds {MAX_RECORD_SIZE}")
    head = HEADER.pack(MAGIC, version, kind, len(body))
    return head + body + CRC.pack(zlib.crc32(body, zlib.crc32(head)))


def decode(data: bytes | bytearray | memoryview) -> Record:
    """The record framed in ``data``, validated; CodecError (with a reason code) for anything else."""
    data = bytes(data)
    kind = check_frame(data)
    rd = Reader(data, HEADER.size, len(data) - CRC.size, KIND_NAMES[kind])
    record = _read_begin(rd, data[2]) if kind == KIND_BEGIN else _READERS[kind](rd)
    rd.finish()
    return record


def check_frame(data: bytes) -> int:
    """Checks size, magic, version, kind, length and CRC of a frame; returns its kind."""
    if len(data) > MAX_RECORD_SIZE:
        raise CodecError("oversize", f"payload of {len(data)} bytes exceeds the record limit of {MAX_RECORD_SIZE}")
    if len(data) < OVERHEAD:
        raise CodecError("truncated", f"payload of {len(data)} bytes is shorter than the {OVERHEAD}-byte frame")
    magic, version, kind, body_len = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise CodecError("magic", f"payload starts with {magic!r}, not a marlguard record ({MAGIC!r})")
    if version not in SUPPORTED_VERSIONS:
        raise CodecError("version", f"schema version {version}, this reader speaks {SUPPORTED_VERSIONS}")
    if kind not in KIND_NAMES:
        raise CodecError("kind", f"record kind {kind} is unknown (known: {sorted(KIND_NAMES)})")
    if body_len + OVERHEAD != len(data):
        reason = "truncated" if body_len + OVERHEAD > len(data) else "length"
        raise CodecError(reason, f"{KIND_NAMES[kind]} frame declares a {body_len}-byte body, payload holds {len(data) - OVERHEAD}")
    (crc,) = CRC.unpack_from(data, len(data) - CRC.size)
    if crc != zlib.crc32(memoryview(data)[: len(data) - CRC.size]):
        raise CodecError("crc", f"{KIND_NAMES[kind]} record fails its CRC32 check")
    return kind
