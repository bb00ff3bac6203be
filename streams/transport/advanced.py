"""Recovery with zenoh.ext: publishers that keep a cache, subscribers that fetch what the live path missed.

A generator's data publishers (begin, step, end, truth) are zenoh.ext *advanced publishers*: each keeps the
last ``cache_messages`` messages it put on its key (one key = one shard x kind of one run), numbers its puts
(Zenoh source info: its global id and a sequence number, which also names the source, source.py), says it is
alive with a liveliness token under ``<key>/@adv/pub/...`` and, every ``heartbeat_s`` when it has put
something new, sends its last sequence number as a heartbeat. A detector's subscriber is an *advanced
subscriber*:

* **history**: on declaration, and whenever a publisher appears later (late-joiner detection, its token), it
  queries the publishers' caches, so a worker that starts or takes over late gets the begins (and the recent
  steps) of the episodes still open on its shards;
* **recovery**: a jump in a publisher's sequence numbers, seen on the next message or heartbeat (the last
  message before a silence is caught by the heartbeat), makes it query that publisher's cache for the
  missing ones, so messages put while a router restarted are delivered late, in their order;
* zenoh.ext drops, silently, messages of a publisher it held while its first history query was in flight when
  that query ends with another query of the publisher still in flight (backfill.py): the first message it
  hands over from each publisher waits until the older cached ones are fetched (subscribe.py);
* what the cache no longer holds is a **miss**: the sample-miss listener is told how many messages of which
  publisher are gone; the subscriber reports them (reason ``unrecovered``) and the steps they held show up
  as the gaps and incomplete episodes the detector reports anyway.

zenoh.ext orders and de-duplicates the samples of each publisher by their sequence numbers; across
publishers (a begin and the steps of its episode) nothing is ordered, so a step may arrive before its
recovered begin: the detector holds such steps for a moment (detector/live/parking.py).

Requirements, found against zenoh 1.10.2: no ``timestamping`` setting is needed (sequence numbers order the
samples; routers timestamp by default anyway). The access-control list must let subscribers query, hold
liveliness tokens and subscribe under the side keys ``<data key>/@adv/**`` (a ``**`` does not match the
verbatim chunk ``@adv``), and let generators declare queryables, reply and put (heartbeats) there (acl.py).

Plain publishers (Zenoh without zenoh.ext, any binding) must keep working. One that sets source info with a
sequence number (marlguard's own plain publishers, source.py) goes through the advanced subscriber like an
advanced one: delivered as it comes, a gap in its numbers reported (a miss), never recovered. One without
source info must not: zenoh.ext orders such messages by their timestamp, which the router stamps, and
silently drops one stamped no later than the last it delivered from that router (measured: 4 of 6,000
messages of two concurrent plain clients lost). So a recovering subscriber (subscribe.py) takes messages with
source info from the advanced subscriber and messages without from a plain one on the same key expression;
each source's messages take one path, in their order.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import zenoh

from marlguard.streams.transport.express import express
from marlguard.streams.transport.source import stamp


@dataclass(frozen=True)
class RecoverySettings:
    """How much a publisher keeps for late and reconnecting subscribers, and how they ask for it."""

    enabled: bool = True  # False: plain publishers and subscribers (gaps are reported, never recovered)
    cache_messages: int = 512  # messages each publisher keeps (per shard x kind); <= 512 x 60 KB = 30 MiB a key
    heartbeat_s: float = 0.25  # a publisher's sporadic heartbeat: the last message's loss is seen within it
    history_max_age_s: float | None = None  # a late joiner asks only for messages younger than this; None: all
    backfill_timeout_s: float = 10.0  # longest a publisher's first message waits for its older ones (backfill.py)

    def __post_init__(self):
        if self.cache_messages < 1 or self.heartbeat_s <= 0 or self.backfill_timeout_s <= 0:
            raise ValueError(f"recovery needs cache_messages >= 1, heartbeat_s > 0 and backfill_timeout_s > 0, not {self}")


RECOVERY = RecoverySettings()
PLAIN = RecoverySettings(enabled=False)


class CachedPublisher:
    """An advanced publisher with a cache, sequence numbers and a liveliness token; its puts carry the send
    time in the attachment (source.py). zenoh.ext sets the source info itself (its global id and sequence
    number). A plain publisher on the same key, never put on, tells whether subscribers match."""

    __slots__ = ("pub", "_probe")

    def __init__(self, session: zenoh.Session, key: str, settings: RecoverySettings = RECOVERY):
        from zenoh import ext

        self.pub = ext.declare_advanced_publisher(
            session, key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE,
            express=express(),
            cache=ext.CacheConfig(settings.cache_messages,
                                  replies_config=ext.RepliesConfig(congestion_control=zenoh.CongestionControl.BLOCK)),
            sample_miss_detection=ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=settings.heartbeat_s),
            publisher_detection=True)
        self._probe = session.declare_publisher(key)

    def put(self, payload) -> None:
        self.pub.put(payload, attachment=stamp())

    @property
    def matching(self) -> bool:
        return self._probe.matching_status.matching

    def undeclare(self) -> None:
        for part in (self.pub, self._probe):
            with contextlib.suppress(Exception):
                part.undeclare()


def declare_recovering_subscriber(session: zenoh.Session, keyexpr: str, callback, on_miss,
                                  allowed_origin: zenoh.Locality, settings: RecoverySettings = RECOVERY):
    """An advanced subscriber on ``keyexpr`` with history (late joiners included) and heartbeat recovery;
    ``on_miss(source: str, n: int)`` hears of the messages that could not be recovered. Returns what to
    undeclare: the subscriber and its miss listener."""
    from zenoh import ext

    sub = ext.declare_advanced_subscriber(
        session, keyexpr, callback, allowed_origin=allowed_origin,
        history=ext.HistoryConfig(detect_late_publishers=True, max_age=settings.history_max_age_s),
        recovery=ext.RecoveryConfig(periodic_queries=None, heartbeat=True))
    listener = sub.sample_miss_listener(lambda miss: on_miss(str(miss.source), miss.nb))
    return [listener, sub]
