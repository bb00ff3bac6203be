"""Golden vectors pin the byte layout of SCHEMA.md: the committed bytes, not what the code does today."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from marlguard.streams.codec.frame import decode, encode
from tests.golden.records import build

VECTORS = json.loads((Path(__file__).parent / "golden" / "vectors.json").read_text())


@pytest.mark.parametrize("vector", VECTORS, ids=[v["name"] for v in VECTORS])
def test_golden_vector(vector):
    record = build(vector["kind"], vector["fields"])
    data = bytes.fromhex(vector["hex"])
    assert encode(record) == data
    assert decode(data) == record


def test_vectors_cover_every_kind():
    assert {v["kind"] for v in VECTORS} == {"begin", "step", "truth", "end", "verdict", "diag"}
    assert {v["fields"].get("env") for v in VECTORS if v["kind"] == "step"} == {"spread", "deception"}


def test_header_of_a_step_vector_reads_as_documented():
    data = bytes.fromhex(next(v["hex"] for v in VECTORS if v["name"] == "step_spread"))
    assert data[:2] == b"MG" and data[2] == 1 and data[3] == 2
    assert int.from_bytes(data[4:8], "little") == len(data) - 12
