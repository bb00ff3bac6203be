"""The messages of a source older than the first one zenoh.ext hands over, fetched from its cache.

zenoh.ext's advanced subscriber (advanced.py) numbers what it delivers per publisher and never delivers a
number at or below the last one it delivered. While its initial history query is in flight it holds a new
publisher's live messages; when that query completes it flushes them only if no other query of that
publisher (its late-joiner query, or the recovery query the first held message started) is in flight, and
the first live message that comes before that other query completes is delivered at once. The messages it
held are then below the last delivered and dropped as duplicates, silently: no miss is reported (found
against zenoh 1.10.2, ``handle_sample`` and ``flush_sequenced_source`` in zenoh-ext's advanced_subscriber.rs;
the same code is on zenoh's main branch). Cached messages that come back after a live one are dropped the same
way. Seen as a late worker's live steps and end of one episode never arriving (tests/test_recovery.py).

The race is over once one message of a publisher went out: zenoh.ext holds nothing of a publisher it has
delivered from (a gap after that is recovered or reported as a miss). So the **first** message delivered from
each publisher, if it is not the publisher's first ever (zenoh.ext numbers from 0), waits while this module
asks that publisher's cache once for everything numbered below it (``<key>/@adv/*/<zid>/<eid>/**?_sn=..<n-1>``,
what zenoh.ext itself asks after a heartbeat). The replies, in their order, then the first message and
whatever of that publisher came meanwhile, go on to the subscriber: every message once, each publisher's in
order. A reply is taken only when its source info names the publisher asked and a number below the first one
(a forged reply carries no source info; acl.py lets only generators reply). A publisher without a cache (a
plain one, source.py, numbering from 1) has no queryable: the query ends at once with nothing. One query per
publisher for a subscriber's life; nothing is asked for a publisher whose first delivered message is its
first.
"""

from __future__ import annotations

import logging
import threading

import zenoh

logger = logging.getLogger(__name__)

_NEW = object()  # a publisher nothing was delivered from yet


class Backfill:
    """Hands ``deliver`` each numbered sample, the first of each publisher after its older cached ones."""

    def __init__(self, session: zenoh.Session, deliver, timeout_s: float = 10.0):
        self.session, self.deliver, self.timeout_s = session, deliver, timeout_s
        self._lock = threading.Lock()
        self._held: dict[tuple[str, int], list | None] = {}  # publisher -> samples waiting; None: settled
        self.fetched = 0  # messages taken from caches that zenoh.ext had not delivered
        self.asked = 0  # publishers whose cache was asked
        self._closed = False

    def on_sample(self, sample: zenoh.Sample) -> None:
        """zenoh.ext's callback (numbered samples only)."""
        info = sample.source_info
        gid = (str(info.source_id.zid), int(info.source_id.eid))
        with self._lock:
            held = self._held.get(gid, _NEW)
            if held is None:
                self.deliver(sample)
                return
            if held is not _NEW:
                held.append(sample)
                return
            if info.source_sn == 0:  # its first: nothing came before it
                self._held[gid] = None
                self.deliver(sample)
                return
            self._held[gid] = [sample]
            self.asked += 1
        threading.Thread(target=self._fetch, args=(gid, str(sample.key_expr), info.source_sn),
                         name="marlguard-backfill", daemon=True).start()

    def _fetch(self, gid: tuple[str, int], key: str, first_sn: int) -> None:
        """Asks publisher ``gid``'s cache for what precedes ``first_sn``, then releases its held samples."""
        selector = f"{key}/@adv/*/{gid[0]}/{gid[1]}/**?_sn=..{first_sn - 1}"
        got: dict[int, zenoh.Sample] = {}
        try:
            for reply in self.session.get(selector, target=zenoh.QueryTarget.ALL,
                                          consolidation=zenoh.ConsolidationMode.NONE,
                                          accept_replies=zenoh.ReplyKeyExpr.ANY, timeout=self.timeout_s):
                s = reply.ok
                info = None if s is None else s.source_info
                if info is not None and (str(info.source_id.zid), int(info.source_id.eid)) == gid \
                        and info.source_sn < first_sn:
                    got[info.source_sn] = s
        except Exception as err:  # a closed session, a refused query: what is held still goes on
            logger.debug("backfill query %s failed: %s", selector, err)
        with self._lock:
            held, self._held[gid] = self._held.get(gid) or [], None
            if self._closed:
                return
            self.fetched += len(got)
            if got:
                logger.info("%d messages of publisher %s/%s before its first one (%d) fetched from its cache",
                            len(got), gid[0], gid[1], first_sn)
            for sn in sorted(got):
                self.deliver(got[sn])
            for sample in held:
                self.deliver(sample)

    def close(self) -> None:
        with self._lock:
            self._closed = True
