"""What a generator process sent, written as it goes, so that a process killed without warning has told.

One text line a record, appended (one ``os.write`` a message) after the record went out (so a line never names a
record that was not sent; a kill can at most leave the last sent record unnamed):

    b <episode> <time_ns>    its begin          s <episode> <t>     a step
    e <episode>              its end            u <episode> <t>     a step sent while its shard had no live
    f <episode>              the publisher named the episode in flight when its shard's detector went away
                             (alive.CoverageWatch): its records logged before this line may be unjudged
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path


class SentLog:
    """Appends the lines above to ``path`` (created; unbuffered: every line is in the file once written)."""

    def __init__(self, path: str | Path):
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def write(self, tag: str, *values: int) -> None:
        self.write_many([(tag, *values)])

    def write_many(self, lines: list[tuple]) -> None:
        """Several lines in one write (a round of steps once it went out)."""
        if lines:
            os.write(self.fd, "".join(" ".join(map(str, line)) + "\n" for line in lines).encode())

    def close(self) -> None:
        os.close(self.fd)


@dataclass
class Sent:
    """One sent log read back: per episode its begin time and the steps that went out."""

    run: str
    begun_ns: dict[int, int] = field(default_factory=dict)
    steps: dict[int, set[int]] = field(default_factory=dict)
    ended: set[int] = field(default_factory=set)
    uncovered: set[tuple[int, int]] = field(default_factory=set)
    in_flight: dict[int, int] = field(default_factory=dict)  # episode -> its steps logged before the note

    @property
    def n_steps(self) -> int:
        return sum(len(s) for s in self.steps.values())


def read_sent(path: str | Path, run: str) -> Sent:
    """Reads a sent log; a torn or unknown line (a kill mid-write) is skipped."""
    out = Sent(run)
    text = Path(path).read_text() if Path(path).exists() else ""
    for line in text.splitlines():
        parts = line.split()
        try:
            tag, nums = parts[0], [int(p) for p in parts[1:]]
        except (IndexError, ValueError):
            continue
        _apply(out, tag, nums)
    return out


def _apply(out: Sent, tag: str, nums: list[int]) -> None:
    if tag == "b" and len(nums) == 2:
        out.begun_ns[nums[0]] = nums[1]
        out.steps.setdefault(nums[0], set())
    elif tag in ("s", "u") and len(nums) == 2:
        out.steps.setdefault(nums[0], set()).add(nums[1])
        if tag == "u":
            out.uncovered.add((nums[0], nums[1]))
    elif tag == "e" and len(nums) == 1:
        out.ended.add(nums[0])
    elif tag == "f" and len(nums) == 1:
        out.in_flight[nums[0]] = len(out.steps.get(nums[0], ()))  # the note covers the steps sent before it
