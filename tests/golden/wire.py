"""The multi-frame messages and the rejects behind messages.json and rejects.json (SCHEMA.md, "Messages" and
"Decoding"), built from the record vectors of records.py.

A reject is bytes that a decoder must refuse, with the reason code it must give. Field-level rejects are
built by patching one field of a valid body at its documented offset and framing it again with a valid CRC,
so the CRC vouches for the bytes and only the field rule can refuse them. ``python -m tests.golden.wire``
rewrites both files; the tests check the decoder against the committed bytes. The version-1 entries come
first and never change; the version-2 ones follow them (``rejects_v2``, ``messages_v2``).
"""

from __future__ import annotations

import json
import struct
import zlib

from tests.golden.records import HERE, vector_bytes

MESSAGES_FILE, REJECTS_FILE = HERE / "messages.json", HERE / "rejects.json"
# Offsets in the body of the step_spread vector (run "run-1"; SCHEMA.md, "Bodies"): env u8, run str (2 + 5),
# episode u64, t u32, n_agents u8, 3 x obs_size u16, n_landmarks u8, target i8, then 54 obs f32, 15 action f32.
ENV, RUN, N_AGENTS, OBS_SIZE, N_LANDMARKS, TARGET = 0, 3, 20, 21, 27, 28
OBS = 29
ACTIONS = OBS + 54 * 4


def record_bytes(name: str) -> bytes:
    """The frame of vector ``name``, in its own version (records.VERSION_OF)."""
    return vector_bytes(name)


def frame(kind: int, body: bytes, version: int = 1) -> bytes:
    """A frame around ``body`` with a valid CRC."""
    head = b"MG" + bytes([version, kind]) + len(body).to_bytes(4, "little")
    return head + body + zlib.crc32(head + body).to_bytes(4, "little")


def patched_step(offset: int, value: bytes) -> bytes:
    """The step_spread frame with ``value`` written at body ``offset``, framed again (CRC valid)."""
    body = bytearray(record_bytes("step_spread")[8:-4])
    body[offset:offset + len(value)] = value
    return frame(2, bytes(body))


def _flip(data: bytes, at: int) -> bytes:
    return data[:at] + bytes([data[at] ^ 0x01]) + data[at + 1:]


def rejects() -> list[tuple[str, str, bytes, str]]:
    """Every reject: those of version 1, then those of version 2."""
    return rejects_v1() + rejects_v2()


def messages() -> list[tuple[str, bytes, list]]:
    """Every message: those of version 1, then those of version 2."""
    return messages_v1() + messages_v2()


# Offset of the execution byte in the body of begin_deception_v2: the last byte (SCHEMA.md, "Bodies").
EXECUTION_FROM_END = 1


# Offset of attributed in the body of alarm_v2: run str (2 + 5), episode u64, t u32, model str (2 + 8),
# statistic str (2 + 5), value f64, threshold f64 (SCHEMA.md, "Bodies").
ALARM_ATTRIBUTED = 7 + 8 + 4 + 10 + 7 + 8 + 8


# Offsets in the body of scores_v2: run str (2 + 5), model_set str (2 + 14), n_models u8, models str (2 + 13,
# 2 + 3), n_rows u16, episode 3 x u64, t 3 x u32, then the scores, model 0's column first (SCHEMA.md, "Bodies").
SCORES_T = 7 + 16 + 1 + 15 + 5 + 2 + 3 * 8
SCORES_VALUES = SCORES_T + 3 * 4


def rejects_scores() -> list[tuple[str, str, bytes, str]]:
    """What a reader of version 2 refuses in a scores record (a kind added to version 2 after the alarm)."""
    body = record_bytes("scores_v2")[8:-4]
    twice = body[:SCORES_T + 4] + struct.pack("<I", 3) + body[SCORES_T + 8:]  # rows 0 and 1 both (42, 3)
    nan = body[:SCORES_VALUES] + struct.pack("<d", float("nan")) + body[SCORES_VALUES + 8:]
    return [
        ("v2_scores_step_twice", "field", frame(8, twice, 2), "a scores record holding step 3 of episode 42 twice"),
        ("v2_scores_nonfinite", "nonfinite", frame(8, nan, 2), "a scores record whose first score is NaN"),
    ]


def rejects_v2() -> list[tuple[str, str, bytes, str]]:
    """What a reader of version 2 refuses in version-2 begins (and the next version, unknown), then in the
    alarm and the scores record (kinds added to version 2)."""
    begin_v2, begin_v1 = record_bytes("begin_deception_v2"), record_bytes("begin_deception")
    alarm = record_bytes("alarm_v2")[8:-4]
    blames_minus_2 = alarm[:ALARM_ATTRIBUTED] + b"\xfe" + alarm[ALARM_ATTRIBUTED + 1:]  # neither an agent nor -1
    inf_threshold = alarm[:ALARM_ATTRIBUTED - 8] + struct.pack("<d", float("inf")) + alarm[ALARM_ATTRIBUTED:]
    bad_code = bytearray(begin_v2[8:-4])
    bad_code[-EXECUTION_FROM_END] = 2  # 0 soft, 1 sampled
    return [
        ("v2_version_3", "version", begin_v2[:2] + bytes([3]) + begin_v2[3:], "version 3, not yet defined"),
        ("v2_begin_execution_code", "field", frame(1, bytes(bad_code), 2), "a begin whose execution code is 2"),
        ("v2_begin_without_execution", "truncated", frame(1, begin_v1[8:-4], 2),
         "a version-1 begin body in a version-2 frame: the execution byte is missing"),
        ("v1_begin_with_execution", "trailing", frame(1, begin_v2[8:-4], 1),
         "a version-2 begin body in a version-1 frame: one byte after its last field"),
        ("v2_alarm_attributed", "field", frame(7, blames_minus_2, 2), "an alarm blaming agent -2"),
        ("v2_alarm_nonfinite", "nonfinite", frame(7, inf_threshold, 2), "an alarm whose threshold is inf"),
        *rejects_scores(),
    ]


def messages_v2() -> list[tuple[str, bytes, list]]:
    """Version-2 messages, and one that mixes versions (each frame is read by its own version)."""
    two_steps = record_bytes("step_spread_v2") * 2  # one layout: the block decoder's path
    return [
        ("v2_begins_of_both_modes", record_bytes("begin_spread_v2") + record_bytes("begin_deception_v2"),
         ["begin_spread_v2", "begin_deception_v2"]),
        ("v2_steps_of_one_layout", two_steps, ["step_spread_v2", "step_spread_v2"]),
        ("v1_and_v2_begins", record_bytes("begin_spread") + record_bytes("begin_deception_v2"),
         ["begin_spread", "begin_deception_v2"]),
        ("v2_alarms", record_bytes("alarm_v2") + record_bytes("alarm_unattributed_v2"),
         ["alarm_v2", "alarm_unattributed_v2"]),
        ("v2_scores", record_bytes("scores_v2") + record_bytes("scores_one_row_v2"), ["scores_v2", "scores_one_row_v2"]),
    ]


def rejects_v1() -> list[tuple[str, str, bytes, str]]:
    """(name, reason, bytes, what is wrong) for every reason code of SCHEMA.md, "Decoding"."""
    step = record_bytes("step_spread")
    truth_body = bytearray(record_bytes("truth")[8:-4])
    truth_body[2 + 5 + 8 + 4] = 2  # overridden u8 must be 0 or 1
    return [
        ("oversize", "oversize", b"MG" + bytes(70_000), "a payload over the 65,536-byte record limit"),
        ("truncated", "truncated", step[:-1], "a step frame one byte short"),
        ("magic", "magic", b"XG" + step[2:], "the first magic byte changed"),
        ("version", "version", step[:2] + bytes([99]) + step[3:], "an unknown schema version"),
        ("kind", "kind", frame(99, step[8:-4]), "an unknown record kind (CRC valid)"),
        ("length", "length", step + b"\x00", "one byte after the frame's CRC"),
        ("crc", "crc", _flip(step, OBS + 8), "one bit of an observation flipped"),
        ("env", "env", patched_step(ENV, b"\x09"), "environment code 9"),
        ("agents", "agents", patched_step(N_AGENTS, b"\x02"), "two agents in a spread step"),
        ("obs_size", "obs_size", patched_step(OBS_SIZE, struct.pack("<H", 17)), "agent 0's observation of 17"),
        ("landmarks", "landmarks", patched_step(N_LANDMARKS, b"\x02"), "two landmarks in a spread step"),
        ("target", "target", patched_step(TARGET, b"\x00"), "a target landmark in spread, which has none"),
        ("nonfinite", "nonfinite", patched_step(OBS, struct.pack("<f", float("nan"))), "a NaN observation"),
        ("action_range", "action_range", patched_step(ACTIONS, struct.pack("<f", 1.5)), "an action of 1.5"),
        ("string", "string", patched_step(RUN, b"\xff"), "a run id that is not UTF-8"),
        ("field", "field", frame(3, bytes(truth_body)), "a truth record whose overridden byte is 2"),
        ("trailing", "trailing", frame(2, step[8:-4] + b"\x00"), "a step body with one byte too many"),
    ]


def messages_v1() -> list[tuple[str, bytes, list]]:
    """(name, message bytes, what it decodes to: a vector name or ["reject", reason] per frame)."""
    two_steps = record_bytes("step_spread") + record_bytes("step_deception")
    mixed = record_bytes("verdict") + patched_step(OBS, struct.pack("<f", float("inf"))) + record_bytes("verdict")
    lost = record_bytes("truth") + _flip(record_bytes("truth"), 10) + record_bytes("truth")
    return [
        ("two_steps", two_steps, ["step_spread", "step_deception"]),
        ("verdicts_around_a_bad_frame", mixed, ["verdict", ["reject", "nonfinite"], "verdict"]),
        ("crc_loses_the_rest", lost, ["truth", ["reject", "crc"]]),
    ]


def main() -> None:
    MESSAGES_FILE.write_text(json.dumps([{"name": n, "hex": b.hex(), "decodes_to": d} for n, b, d in messages()],
                                        indent=1) + "\n")
    REJECTS_FILE.write_text(json.dumps([{"name": n, "reason": r, "what": w, "hex": b.hex()}
                                        for n, r, b, w in rejects()], indent=1) + "\n")
    # rejects.json holds bytes given to a single-record decoder; inside a message a reader sees the same bytes
    # differently where framing is involved (a byte after a frame starts a next frame): messages.json.
    print(f"wrote {MESSAGES_FILE} and {REJECTS_FILE}")


if __name__ == "__main__":
    main()
