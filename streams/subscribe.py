"""Subscribing to records: decode every payload, hand valid ones on, count and report the rest.

Nothing is dropped silently: a payload that does not decode, or decodes to a record that does not belong
on its key, is counted under its reason and published as a ``Diagnostic`` on this component's
diagnostics key. Valid records are queued for the consuming thread, with key, send and receive times.
"""

from __future__ import annotations

import contextlib
import queue
import time
from collections import Counter
from dataclasses import dataclass

import zenoh

from . import keys
from .codec import decode, encode
from .errors import CodecError
from .publish import KIND_OF, read_stamp
from .records import Diagnostic, Record


@dataclass(frozen=True)
class Received:
    record: Record
    key: str
    sent_ns: int | None  # from the attachment; None when the publisher did not stamp it
    received_ns: int


class RecordSubscriber:
    """Decoding subscriber over one or more key expressions; iterate with :meth:`get`.

    The Zenoh callback only decodes and enqueues; the consumer works in its own thread. Use as a
    context manager or call :meth:`close` (Zenoh callback threads are not daemons).
    """

    def __init__(self, session: zenoh.Session, keyexprs: list[str], component: str, instance: str,
                 maxsize: int = 0):
        self.session, self.component, self.instance = session, component, instance
        self.rejects: Counter[str] = Counter()
        self.received = 0
        self._queue: queue.Queue[Received] = queue.Queue(maxsize)
        self._diag = session.declare_publisher(keys.diag_key(component, instance),
                                               congestion_control=zenoh.CongestionControl.BLOCK)
        self._subs = [session.declare_subscriber(k, self._on_sample) for k in keyexprs]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        now = time.time_ns()
        try:
            record = _decode_on_key(sample.payload.to_bytes(), key)
        except CodecError as err:
            self.reject(err.reason, key, str(err))
            return
        self.received += 1
        self._queue.put(Received(record, key, read_stamp(sample.attachment), now))

    def reject(self, reason: str, key: str, message: str) -> None:
        """Counts a rejected payload and reports it on the diagnostics key."""
        self.rejects[reason] += 1
        diag = Diagnostic(self.component, self.instance, "reject", reason, key, message[:900],
                          count=self.rejects[reason], time_ns=time.time_ns())
        with contextlib.suppress(Exception):
            self._diag.put(encode(diag))

    def get(self, timeout_s: float | None = None) -> Received | None:
        """The next valid record, or None after ``timeout_s`` without one."""
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def pending(self) -> int:
        return self._queue.qsize()

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subs = []
        with contextlib.suppress(Exception):
            self._diag.undeclare()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _decode_on_key(payload: bytes, key: str) -> Record:
    """Decodes a payload and checks that it belongs on ``key`` (kind, environment, run)."""
    record = decode(payload)
    try:
        parts = keys.parse_stream_key(key)
    except ValueError:
        return record  # not a stream key (e.g. diagnostics): nothing more to check
    kind = KIND_OF.get(type(record))
    env = getattr(record, "env", parts.env)
    if kind != parts.kind or env != parts.env or record.run != parts.run:
        raise CodecError("key_mismatch", f"a {kind} record of {env}/{record.run} arrived on {key}")
    return record

