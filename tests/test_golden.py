"""Golden vectors pin the byte layout of SCHEMA.md: the committed bytes, not what the code does today."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from marlguard.streams.codec.frame import decode, encode
from marlguard.streams.codec.message import iter_message
from marlguard.streams.errors import CodecError
from tests.conftest import REPO
from tests.golden.records import ALL_VECTORS as RECORDS
from tests.golden.records import VECTORS_V2, build

GOLDEN = Path(__file__).parent / "golden"
VECTORS = json.loads((GOLDEN / "vectors.json").read_text())
MESSAGES = json.loads((GOLDEN / "messages.json").read_text())
REJECTS = json.loads((GOLDEN / "rejects.json").read_text())


@pytest.mark.parametrize("vector", VECTORS, ids=[v["name"] for v in VECTORS])
def test_golden_vector(vector):
    record = build(vector["kind"], vector["fields"])
    data = bytes.fromhex(vector["hex"])
    version = vector.get("version", 1)  # version-1 entries predate the key and never change
    assert encode(record, version) == data and data[2] == version
    assert decode(data) == record
    if version == 2:
        assert encode(record) == data, "writers frame every record in version 2"


@pytest.mark.parametrize("version", [1, 2])
def test_vectors_cover_every_kind(version):
    of = [v for v in VECTORS if v.get("version", 1) == version]
    kinds = {"begin", "step", "truth", "end", "verdict", "diag"} | ({"alarm", "scores"} if version == 2 else set())
    assert {v["kind"] for v in of} == kinds  # the alarm and the scores came later, in version-2 frames only
    assert {v["fields"].get("env") for v in of if v["kind"] == "step"} == {"spread", "deception"}
    executions = {v["fields"].get("execution") for v in of if v["kind"] == "begin"}
    assert executions == ({None} if version == 1 else {"soft", "sampled"})


def test_header_of_a_step_vector_reads_as_documented():
    data = bytes.fromhex(next(v["hex"] for v in VECTORS if v["name"] == "step_spread"))
    assert data[:2] == b"MG" and data[2] == 1 and data[3] == 2
    assert int.from_bytes(data[4:8], "little") == len(data) - 12


def test_a_version_2_body_differs_from_version_1_only_in_begin():
    by_name = {v["name"]: bytes.fromhex(v["hex"]) for v in VECTORS}
    for name, (kind, _) in VECTORS_V2.items():
        v1, v2 = by_name[name.removesuffix("_v2")], by_name[name]
        if kind == "begin":  # the execution byte after episode_len: 0 soft, 1 sampled
            assert v2[8:-5] == v1[8:-4] and v2[-5] == ("soft", "sampled").index(RECORDS[name][1]["execution"])
        else:
            assert v2[8:-4] == v1[8:-4]


def test_a_version_1_begin_reads_with_no_execution_and_cannot_be_written_as_version_2():
    v1 = decode(bytes.fromhex(next(v["hex"] for v in VECTORS if v["name"] == "begin_spread")))
    assert v1.execution is None
    with pytest.raises(CodecError) as err:
        encode(v1)
    assert err.value.reason == "field" and "execution" in str(err.value)


@pytest.mark.parametrize("reject", REJECTS, ids=[r["name"] for r in REJECTS])
def test_golden_reject(reject):
    with pytest.raises(CodecError) as err:
        decode(bytes.fromhex(reject["hex"]))
    assert err.value.reason == reject["reason"], reject["what"]


def test_rejects_cover_every_reason_schema_md_lists():
    decoding = (REPO / "streams" / "SCHEMA.md").read_text().split("## Decoding", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"`([a-z_]+)`", decoding.split("Checks run", 1)[0]))
    assert listed == {r["reason"] for r in REJECTS}


@pytest.mark.parametrize("message", MESSAGES, ids=[m["name"] for m in MESSAGES])
def test_golden_message(message):
    got = list(iter_message(bytes.fromhex(message["hex"])))
    assert len(got) == len(message["decodes_to"])
    for item, want in zip(got, message["decodes_to"], strict=True):
        if isinstance(want, list):
            assert isinstance(item, CodecError) and item.reason == want[1]
        else:
            assert item == build(*RECORDS[want])


def test_golden_files_are_what_their_generators_write():
    from tests.golden import wire

    assert [m["hex"] for m in MESSAGES] == [b.hex() for _, b, _ in wire.messages()]
    assert [r["hex"] for r in REJECTS] == [b.hex() for _, _, b, _ in wire.rejects()]


@pytest.mark.parametrize("added", [7, 8])
def test_a_reader_that_predates_a_kind_rejects_it_as_kind_and_the_rest_of_its_message(added, monkeypatch):
    """Rule 3: such a reader is this codec with the kind (and every later one) unknown; it refuses the frame
    with reason ``kind`` before reading its body, and the rest of the message with it."""
    from marlguard.streams.codec import frame

    name = {7: "alarm_v2", 8: "scores_v2"}[added]
    data = bytes.fromhex(next(v["hex"] for v in VECTORS if v["name"] == name))
    assert decode(data) == build(*RECORDS[name])  # today's reader reads it
    monkeypatch.setattr(frame, "KIND_NAMES", {k: n for k, n in frame.KIND_NAMES.items() if k < added})
    with pytest.raises(CodecError) as err:
        decode(data)
    assert err.value.reason == "kind"
    got = list(iter_message(data + data))
    assert [e.reason for e in got] == ["kind"] and "unread" in str(got[0])
