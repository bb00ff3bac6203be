"""When a subscriber could not have received a message live, so that one it has came through recovery.

zenoh.ext hands over history and recovered samples exactly like live ones. What tells them apart is the
send time in the attachment (source.py): a message sent before this subscriber was declared, or while its
session had no open transport (from the close of its last transport to the opening of the next: a router
restart, a lost link), cannot have been routed to it live; it came from a publisher's cache. Records of such
messages are **recovered**. The count is a lower bound: a message lost in flight just before the transport
closed and recovered later was sent while the link still looked open, and is not counted. Both clocks are
read on different hosts when the generator runs elsewhere; on one host they are the same clock.
"""

from __future__ import annotations

import contextlib
import threading
import time

import zenoh

LIVE, HISTORY, OUTAGE = 0, 1, 2
"""How a message reached a subscriber: live; sent before it subscribed (history); sent while it had no transport
(recovery after an outage)."""


class Reach:
    """The intervals of wall-clock time (ns) in which a session could not receive live messages."""

    def __init__(self, session: zenoh.Session):
        self.joined_ns = time.time_ns()
        self._blind: list[tuple[int, int]] = []  # closed intervals [from, to]
        self._since: int | None = None  # start of the interval going on now (no transport open)
        self._open: set[str] = set()
        self.back_at = 0.0  # time.monotonic() when the last outage ended (0: none yet)
        self._lock = threading.Lock()
        self._listener = None
        with contextlib.suppress(Exception):  # a session that cannot tell: only the join is known
            self._listener = session.info.declare_transport_events_listener(self._on_event, history=True)

    def _on_event(self, event) -> None:
        now, zid = time.time_ns(), str(event.transport.zid)
        with self._lock:
            if event.kind == zenoh.SampleKind.DELETE:
                self._open.discard(zid)
                if not self._open and self._since is None:
                    self._since = now
            else:
                self._open.add(zid)
                if self._since is not None:
                    self._blind.append((self._since, now))
                    self._since = None
                    self.back_at = time.monotonic()

    @property
    def offline(self) -> bool:
        """Whether the session has no open transport now (its router is gone)."""
        return self._since is not None

    def how(self, sent_ns: int | None) -> int:
        """LIVE, HISTORY or OUTAGE for a message sent at ``sent_ns`` (None: unknown, counted live)."""
        if sent_ns is None:
            return LIVE
        if sent_ns < self.joined_ns:
            return HISTORY
        if self._since is not None and sent_ns >= self._since:
            return OUTAGE
        return OUTAGE if any(a <= sent_ns <= b for a, b in self._blind) else LIVE

    def close(self) -> None:
        if self._listener is not None:
            with contextlib.suppress(Exception):
                self._listener.undeclare()
