"""Records of an episode whose begin has not come yet, held for a moment in case it comes through recovery.

zenoh.ext orders each publisher's messages, not the begin publisher's against the step publisher's: after a
router restart or at a late worker's start, an episode's recovered begin can arrive after steps of it
(streams/transport/advanced.py). Such records (steps, ends) wait here up to ``hold_s``; when the begin
arrives they are handled in the order they came, as if they had come after it. What is still waiting after
``hold_s`` is handed back to be reported as before (``no_begin``). Bounded: beyond ``most`` records held, a
record without a begin is reported at once; so is one of an episode whose begin came and was refused.

Likewise an episode's end can come before its last steps (the end publisher's messages are not ordered
against the step publisher's, and a subscriber's first message of a publisher waits for its older cached ones:
streams/transport/backfill.py). Closed at once, the episode would be reported incomplete and its late steps
``no_begin``. So an end whose episode still misses steps at its tail waits too, up to ``hold_s``
(:meth:`defer_end`), and is closed as soon as the episode has them or the time is up (:meth:`ends_due`).
"""

from __future__ import annotations

import time


class OrphanPark:
    def __init__(self, hold_s: float = 1.0, most: int = 50_000):
        self.hold_s, self.most = hold_s, most
        self._held: dict[tuple[str, int], tuple[float, list]] = {}  # episode -> (first held, records); in order
        self._refused: dict[tuple[str, int], None] = {}  # episodes whose begin was refused (the last 10,000)
        self.n = 0
        self._ends: list[tuple] = []  # (end record, key) waiting for their episode's last steps
        self._end_since: dict[tuple[str, int], float] = {}  # episode -> when its end first waited

    def refuse(self, key: tuple[str, int]) -> list:
        """Episode ``key``'s begin was refused: nothing of it is held from now on; returns what was."""
        self._refused[key] = None
        if len(self._refused) > 10_000:
            del self._refused[next(iter(self._refused))]
        return self.claim(key)

    def hold(self, key: tuple[str, int], got) -> bool:
        """Holds ``got`` (a Received) of episode ``key``; False when it cannot (full, or holding is off)."""
        if self.hold_s <= 0 or self.n >= self.most or key in self._refused:
            return False
        entry = self._held.get(key)
        if entry is None:
            entry = self._held[key] = (time.monotonic(), [])
        entry[1].append(got)
        self.n += 1
        return True

    def claim(self, key: tuple[str, int]) -> list:
        """The records held for episode ``key``, in arrival order (its begin just came)."""
        entry = self._held.pop(key, None)
        if entry is None:
            return []
        self.n -= len(entry[1])
        return entry[1]

    def expired(self) -> list:
        """Records held longer than ``hold_s`` (their begin never came), oldest first."""
        cut, out = time.monotonic() - self.hold_s, []
        while self._held:
            key, (since, records) = next(iter(self._held.items()))
            if since > cut:
                break
            del self._held[key]
            self.n -= len(records)
            out.extend(records)
        return out

    def drain(self) -> list:
        """Every record still held (at shutdown); from now on nothing is held, no end waits."""
        out = [g for _, records in self._held.values() for g in records]
        self._held.clear()
        self.n = 0
        self.hold_s = 0.0
        return out

    def defer_end(self, rec, key: str) -> bool:
        """Holds the end ``rec`` (on ``key``) of an episode that misses steps at its tail; False once it waited
        ``hold_s`` (or holding is off): then it closes the episode now."""
        episode = (rec.run, rec.episode)
        since = self._end_since.setdefault(episode, time.monotonic())
        if self.hold_s <= 0 or time.monotonic() - since >= self.hold_s:
            del self._end_since[episode]
            return False
        self._ends.append((rec, key))
        return True

    def ends_due(self, complete) -> list[tuple]:
        """The waiting ends to close now (``complete(rec)``: the episode has its last steps; or time is up)."""
        if not self._ends:
            return []
        now, due, still = time.monotonic(), [], []
        for rec, key in self._ends:
            since = self._end_since.get((rec.run, rec.episode), now)
            finished = complete(rec)
            (due if finished or now - since >= self.hold_s else still).append((rec, key))
            if finished:
                self._end_since.pop((rec.run, rec.episode), None)
        self._ends = still
        return due

    def drain_ends(self) -> list[tuple]:
        """Every waiting end (at shutdown)."""
        out, self._ends = self._ends, []
        self._end_since.clear()
        return out
