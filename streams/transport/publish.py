"""Publishing records: one long-lived publisher per shard x kind, reliable, congestion control BLOCK.

The send time rides in the Zenoh attachment (8 bytes, little-endian nanoseconds since the epoch), not in
the payload, so records stay reproducible while latency stays measurable. Every put names its source in
Zenoh's source info, so a detector can bind an episode to the session that began it (source.py). A
generator's kinds (begin, step, end, truth) go out on advanced publishers with a cache by default, so
subscribers that join late or lose their router recover what they missed (advanced.py); a detector's kinds
(verdict, alarm, scores) on plain ones (the access-control list lets only generators answer queries).
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
import zenoh

from marlguard.streams.codec.block import encode_step_frames
from marlguard.streams.codec.frame import encode
from marlguard.streams.codec.message import MESSAGE_TARGET, encode_messages
from marlguard.streams.records import Alarm, Begin, End, Record, Scores, Step, Truth, Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.advanced import RECOVERY, CachedPublisher, RecoverySettings
from marlguard.streams.transport.express import express
from marlguard.streams.transport.source import SourcedPublisher, read_stamp, stamp

__all__ = ["KIND_OF", "RecordPublisher", "read_stamp", "stamp"]  # the attachment's helpers, where they were

KIND_OF = {Begin: "begin", Step: "step", Truth: "truth", End: "end", Verdict: "verdict", Alarm: "alarm",
           Scores: "scores"}


class RecordPublisher:
    """Publishes the records of one run of one environment on their stream keys.

    Use as a context manager, or call :meth:`close`; closing drains first, so the tail is not lost.
    """

    def __init__(self, session: zenoh.Session, env: str, run: str, n_shards: int,
                 kinds: tuple[str, ...] = keys.GENERATOR_KINDS, recovery: RecoverySettings = RECOVERY):
        self.session, self.env, self.run, self.n_shards = session, env, run, n_shards
        self.kinds = kinds
        self.sent = 0
        self._pubs: dict[tuple[int, str], SourcedPublisher | CachedPublisher] = {}
        for shard in range(n_shards):
            for kind in kinds:
                self._pubs[shard, kind] = self._declare(keys.stream_key(env, shard, run, kind), kind, recovery)
        # A generator's liveliness token (alive/generator/<run>): detectors close the run's open episodes
        # as incomplete when it disappears (process killed, link lost); undeclared after the final drain.
        self._token = session.liveliness().declare_token(keys.alive_key("generator", run)) if "step" in kinds else None
        self.coverage = None  # an alive.CoverageWatch: hold records whose shard has no live detector
        self._closed = False

    def _declare(self, key: str, kind: str, recovery: RecoverySettings):
        if recovery.enabled and kind in keys.GENERATOR_KINDS:
            return CachedPublisher(self.session, key, recovery)
        return SourcedPublisher(self.session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE,
            express=express()))

    def hold_while_uncovered(self, hold_s: float, say=print) -> None:
        """From now on, wait up to ``hold_s`` before a record whose shard no live detector serves."""
        from marlguard.streams.transport.alive import CoverageWatch

        self.coverage = CoverageWatch(self.session, self.env, self.n_shards, hold_s, say)

    def publish(self, record: Record) -> None:
        """Encodes and sends one record on the key of its kind and of its episode's shard."""
        self.publish_bytes(record.episode, KIND_OF[type(record)], encode(record))

    def publish_bytes(self, episode: int, kind: str, payload: bytes) -> None:
        shard = keys.shard_of(episode, self.n_shards)
        self._covered(shard, (episode,))
        self._pubs[shard, kind].put(payload)
        self.sent += 1

    def _covered(self, shard: int, episodes) -> None:
        """With a coverage watch: waits while ``shard`` has no live detector, and notes what goes out."""
        if self.coverage is None:
            return
        if self.coverage.uncovered:
            self.coverage.hold(shard)
        for episode in episodes:
            self.coverage.sent(shard, episode)

    def publish_many(self, records: list[Record]) -> None:
        """Sends ``records`` in as few messages as their keys allow, keeping their order where it matters.

        A run of consecutive records of one kind is split by shard and each shard's part goes out as
        messages of many frames; a change of kind ends the run, so an episode's begin still precedes its
        steps, and its steps its end, on the subscriber's side.
        """
        start = 0
        for i in range(1, len(records) + 1):
            if i == len(records) or type(records[i]) is not type(records[start]):
                self._publish_run(records[start:i])
                start = i

    def _publish_run(self, run: list[Record]) -> None:
        kind = KIND_OF[type(run[0])]
        by_shard: dict[int, list[Record]] = {}
        for r in run:
            by_shard.setdefault(keys.shard_of(r.episode, self.n_shards), []).append(r)
        for shard, mine in by_shard.items():
            self._covered(shard, (r.episode for r in mine))
            frames = encode_step_frames(mine) if kind == "step" else None  # column-wise: a third of the cost
            if frames is not None:
                self._put_frames(self._pubs[shard, kind], frames)
            else:
                for payload in encode_messages(mine):
                    self._pubs[shard, kind].put(payload)
            self.sent += len(mine)

    def publish_frames(self, kind: str, frames, episodes) -> None:
        """Sends ready-made frames (an (n, frame_len) uint8 array, one record a row, e.g. from
        codec_verdicts) of episodes ``episodes`` on their shards' keys, as few messages as fit."""
        shards = np.asarray(episodes, np.int64) % self.n_shards  # keys.shard_of, for an array
        for shard in sorted(set(shards.tolist())):
            mine = frames[shards == shard] if self.n_shards > 1 else frames
            self._covered(shard, (e for e, s in zip(episodes, shards.tolist(), strict=True) if s == shard))
            self._put_frames(self._pubs[shard, kind], mine)
            self.sent += len(mine)

    @staticmethod
    def _put_frames(pub, frames) -> None:
        per_message = max(1, MESSAGE_TARGET // max(1, frames.shape[1]))
        for k in range(0, len(frames), per_message):
            pub.put(frames[k : k + per_message].tobytes())

    def matched(self, kind: str = "step") -> bool:
        """Whether every shard's publisher of ``kind`` has a matching subscriber now."""
        return all(p.matching for (_, k), p in self._pubs.items() if k == kind)

    def wait_for_subscribers(self, timeout_s: float, kind: str = "step") -> bool:
        """Waits until subscribers match every shard (matching_status is False right after declare)."""
        deadline = time.monotonic() + timeout_s
        while not self.matched(kind):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def drain(self, linger_s: float = 0.05) -> None:
        """Returns once the router has everything sent so far.

        Closing right after the last put lost the tail; a liveliness query travels the same link behind
        the puts, so its answer means the router has received them. ``linger_s`` leaves it time to forward.
        """
        with contextlib.suppress(Exception):
            for _ in self.session.liveliness().get(keys.ALIVE_ALL, timeout=2.0):
                pass
        time.sleep(linger_s)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.drain()
        for pub in self._pubs.values():
            with contextlib.suppress(Exception):
                pub.undeclare()
        if self._token is not None:
            with contextlib.suppress(Exception):
                self._token.undeclare()
        if self.coverage is not None:
            self.coverage.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
