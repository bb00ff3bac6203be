"""Live publishing of generated episodes: step-major across the batch, optionally paced."""

from __future__ import annotations

import contextlib
import sys
import time

from marlguard.streams import alive
from marlguard.streams.publish import RecordPublisher
from marlguard.streams.session import open_session


class ZenohSink:
    """Publishes every batch's records; waits for detectors first when asked; drains and closes at the end."""

    def __init__(self, args):
        from .cli import client_settings

        self.session = open_session(client_settings(args))
        self.pub = RecordPublisher(self.session, args.env, args.run, args.shards)
        self.period = 1.0 / args.steps_per_s if args.steps_per_s > 0 else 0.0
        if args.wait_detectors > 0:
            missing = alive.wait_for_detectors(self.session, args.env, args.shards, args.wait_detectors)
            if missing:
                print(f"marlguard generate: no detector covers shards {sorted(missing)} after "
                      f"{args.wait_detectors:g} s; publishing anyway", file=sys.stderr)
            # A detector that dies later: hold its shards' records until a replacement is up (keys.py).
            self.pub.hold_while_uncovered(args.wait_detectors, say=lambda m: print(f"marlguard generate: {m}",
                                                                                   file=sys.stderr, flush=True))
        self._next = time.perf_counter()

    def add(self, batch) -> None:
        """Publishes the batch round by round (all episodes' step t as one message per shard), pacing
        whole rounds: at --steps-per-s R a round of B steps is followed by a pause of B / R seconds."""
        from marlguard.streams.records import Step

        for records in batch.live_rounds():
            self.pub.publish_many(records)
            if self.period and records and isinstance(records[0], Step):
                self._next += self.period * len(records)
                delay = self._next - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)

    def close(self) -> None:
        self.pub.close()
        if self.pub.coverage is not None and self.pub.coverage.uncovered_sent:
            print(f"marlguard generate: {self.pub.coverage.uncovered_sent} records went out while their shard had "
                  "no live detector", file=sys.stderr)
        with contextlib.suppress(Exception):
            self.session.close()

    def abort(self) -> None:
        self.close()
