"""Live publishing of generated episodes: step-major across the batch, optionally paced."""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass

from marlguard.streams.transport import alive
from marlguard.streams.transport.publish import RecordPublisher
from marlguard.streams.transport.session import SessionSettings, open_session

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PublishConfig:
    """Where and how a generator publishes: one run's records on the streams contract's keys."""

    settings: SessionSettings  # the Zenoh session (client of a router by default)
    env: str
    run: str  # the run id on every key
    shards: int = 1  # episode id mod shards picks the key
    steps_per_s: float = 0.0  # pacing of whole rounds; 0 = as fast as possible
    wait_detectors: float = 0.0  # seconds to wait for detectors covering every shard (and to hold orphans)


class ZenohSink:
    """Publishes every batch's records; waits for detectors first when asked; drains and closes at the end."""

    def __init__(self, config: PublishConfig):
        self.session = open_session(config.settings)
        self.pub = RecordPublisher(self.session, config.env, config.run, config.shards)
        self.period = 1.0 / config.steps_per_s if config.steps_per_s > 0 else 0.0
        if config.wait_detectors > 0:
            missing = alive.wait_for_detectors(self.session, config.env, config.shards, config.wait_detectors)
            if missing:
                log.warning("no detector covers shards %s after %g s; publishing anyway", sorted(missing),
                            config.wait_detectors)
            # A detector that dies later: hold its shards' records until a replacement is up (keys.py).
            self.pub.hold_while_uncovered(config.wait_detectors, say=log.warning)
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
            log.warning("%d records went out while their shard had no live detector",
                        self.pub.coverage.uncovered_sent)
        with contextlib.suppress(Exception):
            self.session.close()

    def abort(self) -> None:
        self.close()
