"""Subscribing to records: decode every payload, hand valid ones on, count and report the rest.

Nothing is dropped silently: a payload that does not decode, or decodes to a record that does not belong
on its key, is counted under its reason and published as a ``Diagnostic`` on this component's
diagnostics key. Valid records are queued for the consuming thread, with key, send and receive times and
the source of their message (source.py); with ``recovery`` the subscription is an advanced one (advanced.py)
and each record says whether it can only have come through history or recovery (reach.py), while messages
lost for good are reported with reason ``unrecovered``. Diagnostics go out with congestion control DROP at background
priority: a flood of rejects nobody reads fast enough must never hold up the data path.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import os
import threading
import time
from collections import Counter
from dataclasses import dataclass

import zenoh

from marlguard.streams.codec.frame import encode
from marlguard.streams.codec.message import iter_message
from marlguard.streams.codec.runs import join_single_steps
from marlguard.streams.errors import CodecError
from marlguard.streams.records import Diagnostic, Record
from marlguard.streams.transport import keys
from marlguard.streams.transport.advanced import RecoverySettings, declare_recovering_subscriber
from marlguard.streams.transport.backfill import Backfill
from marlguard.streams.transport.publish import KIND_OF
from marlguard.streams.transport.reach import Reach
from marlguard.streams.transport.source import read_attachment, source_of


# slots, not frozen: one is made a record on the hot path, and a frozen dataclass's __init__ costs three
# times as much (it sets each field through object.__setattr__). Treat it as read-only all the same.
@dataclass(slots=True)
class Received:
    record: Record
    key: str
    sent_ns: int | None  # from the attachment; None when the publisher did not stamp it
    received_ns: int
    source: str | None = None  # who sent its message (source.py); None: anonymous
    recovered: int = 0  # reach.LIVE; HISTORY or OUTAGE: sent when this subscriber could not receive it live


class RecordSubscriber:
    """Decoding subscriber over one or more key expressions; iterate with :meth:`get`.

    The Zenoh callback only enqueues the payload; :meth:`get` decodes it in the consumer's thread, so
    rejects are counted as the consumer reaches them. zenoh-python runs each subscriber's callback on a
    thread of its own, so records of *different* subscribers reach the queue in any order: subscribe to
    everything that must stay in order (an episode's begin, steps and end) with one key expression, and
    narrow it with ``kinds`` (checked on the key, before any decoding). ``allowed_origin``
    ``zenoh.Locality.REMOTE`` leaves out what this process's own session puts on those keys (a detector's
    verdicts under its own subscription). ``recovery`` (enabled): advanced subscribers with history and
    recovery instead of plain ones (advanced.py). Use as a context manager or call :meth:`close` (Zenoh callback
    threads are not daemons).
    """

    def __init__(self, session: zenoh.Session, keyexprs: list[str], component: str, instance: str,
                 max_pending: int = 200_000, kinds: set[str] | None = None,
                 allowed_origin: zenoh.Locality = zenoh.Locality.ANY, recovery: RecoverySettings | None = None,
                 join_steps: bool | None = None):
        self.session, self.component, self.instance = session, component, instance
        self.keyexprs = list(keyexprs)
        # join_steps: consecutive one-step messages on one key are decoded as one block (codec/runs.py);
        # None: on unless MARLGUARD_DECODE=per-message (the old path: the benchmark's same-run baseline)
        self.join_steps = os.environ.get("MARLGUARD_DECODE") != "per-message" if join_steps is None else join_steps
        self.rejects: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()  # other kinds on the same keys (``kinds``), not inputs
        self.received = 0
        self.kinds = kinds
        self.max_pending = max_pending
        self._closed = False
        # A deque with an event, not queue.Queue: appends and pops are atomic under the GIL and cost a
        # fraction of Queue's locking.
        self._queue: collections.deque[tuple] = collections.deque()
        self._ready = threading.Event()
        self._decoded: collections.deque[Received] = collections.deque()  # the rest of a message's records
        self._peak_pending = 0  # most messages seen waiting behind the one being read, since last asked
        # DROP at background priority: when the diagnostics' readers fall behind, diagnostics are lost (each
        # carries its reason's running count, so a reader sees the hole), never the records' ingest.
        self._diag = session.declare_publisher(keys.diag_key(component, instance),
                                               congestion_control=zenoh.CongestionControl.DROP,
                                               priority=zenoh.Priority.BACKGROUND)
        self._misses: collections.deque[tuple[str, str, int]] = collections.deque()  # (keyexpr, source, n)
        self.reach = self.backfill = None
        if recovery is not None and recovery.enabled:
            self.reach = Reach(session)  # before the subscription: history must count as recovered
            self.backfill = Backfill(session, self._on_sample, recovery.backfill_timeout_s)  # (backfill.py)
            self._subs = []
            for k in keyexprs:  # numbered messages through zenoh.ext, the rest as before (advanced.py)
                self._subs += declare_recovering_subscriber(
                    session, k, self._on_numbered, lambda src, n, k=k: self._misses.append((k, src, n)),
                    allowed_origin, recovery)
                self._subs.append(session.declare_subscriber(k, self._on_unnumbered, allowed_origin=allowed_origin))
        else:
            self._subs = [session.declare_subscriber(k, self._on_sample, allowed_origin=allowed_origin)
                          for k in keyexprs]

    def _on_numbered(self, sample: zenoh.Sample) -> None:
        if sample.source_info is None:
            return
        if self.kinds is not None and str(sample.key_expr).rsplit("/", 1)[-1] not in self.kinds:
            self._on_sample(sample)  # counted as ignored there; nothing to fetch for it
        else:
            self.backfill.on_sample(sample)

    def _on_unnumbered(self, sample: zenoh.Sample) -> None:
        if sample.source_info is None:
            self._on_sample(sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on Zenoh's thread: take the bytes and go. Decoding happens in the consumer's thread, which
        # measured 2x faster than decoding here (fewer GIL hand-overs per record).
        key = str(sample.key_expr)
        if self.kinds is not None:
            kind = key[key.rfind("/") + 1 :]
            if kind not in self.kinds:
                self.ignored[kind] += 1
                return
        while len(self._queue) >= self.max_pending and not self._closed:
            # Backpressure: holding Zenoh's thread stops reading the socket, so a BLOCK publisher waits
            # instead of this process growing without bound.
            time.sleep(0.001)
        self._queue.append((sample.payload.to_bytes(), key, sample.attachment, time.time_ns(), sample.source_info))
        self._ready.set()

    def _decode(self, raw) -> list[Received]:
        """The valid records of one message; each frame that does not decode is counted and reported.
        Attachment and source are read once for the message, not once a frame."""
        payload, key, attachment, now, info = raw
        stamp = self._stamp(attachment, info)
        out = []
        for item in iter_message(payload):
            if not isinstance(item, CodecError):
                item = _check_on_key(item, key)
            if isinstance(item, CodecError):
                self.reject(item.reason, key, str(item))
            else:
                out.append(Received(item, key, stamp[0], now, *stamp[1:]))
        self.received += len(out)
        return out

    def reject(self, reason: str, key: str, message: str, n: int = 1) -> None:
        """Counts ``n`` rejected payloads (or records) and reports them on the diagnostics key."""
        self.rejects[reason] += n
        self.report("reject", reason, key, message, self.rejects[reason])

    def report(self, kind: str, reason: str, key: str, message: str, count: int) -> None:
        """Publishes a Diagnostic of ``kind`` on this component's diagnostics key (lost, never blocking, when
        its readers fall behind)."""
        diag = Diagnostic(self.component, self.instance, kind, reason, key, message[:900], count=count,
                          time_ns=time.time_ns())
        with contextlib.suppress(Exception):
            self._diag.put(encode(diag))

    def get(self, timeout_s: float | None = None) -> Received | None:
        """The next valid record, or None after ``timeout_s`` without one (rejects are skipped, counted)."""
        if not self._decoded:
            self._decoded.extend(self.get_batch(timeout_s))
        return self._decoded.popleft() if self._decoded else None

    def get_batch(self, timeout_s: float | None = None) -> list[Received]:
        """The valid records of the next message (and of every message already waiting behind it, up to
        a few thousand records), or [] after ``timeout_s`` without one."""
        if self._decoded:
            out = list(self._decoded)
            self._decoded.clear()
            return out
        while self._misses:  # zenoh.ext's miss listener runs on its own thread: reported here, in order
            keyexpr, src, n = self._misses.popleft()
            self.reject("unrecovered", keyexpr, f"{n} messages of publisher {src} were lost and are not in its "
                        "cache any more", n)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        out: list[Received] = []
        while not out:
            raw = self._pop(deadline)
            if raw is None:
                return out
            out = self._decode_waiting(raw)
        self._peak_pending = max(self._peak_pending, len(self._queue))
        while len(out) < 4096 and self._queue:
            out.extend(self._decode_waiting(self._queue.popleft()))
        return out

    def _stamp(self, attachment, info) -> tuple[int, str | None, int]:
        """(send time, source, how it came: reach.py) of one message, read once for all its records."""
        sent, publisher_id = read_attachment(attachment)
        return sent, source_of(info, publisher_id), 0 if self.reach is None else self.reach.how(sent)

    def _decode_waiting(self, raw) -> list[Received]:
        """The records of ``raw`` and of the one-step messages of its size on its key queued right behind
        it, decoded as one block when they join into one (codec/runs.py); else each message frame by frame."""
        if not self.join_steps or not self._queue:
            return self._decode(raw)
        group = [raw]
        key, size = raw[1], len(raw[0])
        while len(group) < 512 and self._queue and self._queue[0][1] == key and len(self._queue[0][0]) == size:
            group.append(self._queue.popleft())
        steps = join_single_steps([g[0] for g in group]) if len(group) > 1 else None
        if steps is None or _check_on_key(steps[0], key) is not steps[0]:
            return [r for g in group for r in self._decode(g)]  # frame by frame names what is wrong
        out = []
        for rec, (_, _, attachment, now, info) in zip(steps, group, strict=True):
            sent, source, recovered = self._stamp(attachment, info)
            out.append(Received(rec, key, sent, now, source, recovered))
        self.received += len(out)
        return out

    def _pop(self, deadline: float | None):
        while True:
            try:
                return self._queue.popleft()
            except IndexError:
                pass
            self._ready.clear()
            if self._queue:  # arrived between the failed pop and the clear
                continue
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not self._ready.wait(wait):
                return self._queue.popleft() if self._queue else None

    def pending(self) -> int:
        return len(self._queue)

    def take_peak_pending(self) -> int:
        """The most messages that waited behind the one being read since the last call (then starts anew).
        The queue is usually empty the moment a status line is written, even while the reader falls behind;
        the peak shows the backlog the reader met."""
        peak, self._peak_pending = max(self._peak_pending, len(self._queue)), 0
        return peak

    def oldest_pending_ns(self) -> int | None:
        """Receive time of the oldest record still queued; None when the queue is empty."""
        try:
            return self._queue[0][3]
        except IndexError:
            return None

    def close(self) -> None:
        self._closed = True
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subs = []
        if self.reach is not None:
            self.reach.close()
            self.backfill.close()
        with contextlib.suppress(Exception):
            self._diag.undeclare()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _check_on_key(record: Record, key: str) -> Record | CodecError:
    """``record``, or the key_mismatch error when it does not belong on ``key`` (kind, environment, run)."""
    parts = _key_parts(key)
    if parts is None:
        return record  # not a stream key (e.g. diagnostics): nothing more to check
    kind = KIND_OF.get(type(record))
    env = getattr(record, "env", parts.env)
    if kind != parts.kind or env != parts.env or record.run != parts.run:
        return CodecError("key_mismatch", f"a {kind} record of {env}/{record.run} arrived on {key}")
    return record


@functools.lru_cache(maxsize=4096)
def _key_parts(key: str) -> keys.StreamKey | None:
    """The parts of a stream key, parsed once per key string (a subscriber sees a few keys many times);
    None for a key that is not a stream key."""
    try:
        return keys.parse_stream_key(key)
    except ValueError:
        return None
