"""Liveliness: who is up, and which shards the running detectors cover."""

from __future__ import annotations

import contextlib
import time

import zenoh

from marlguard.streams.transport import keys


def declare_detector(session: zenoh.Session, instance: str, env: str, n_shards: int, shards: list[int]):
    """The token a detector holds while it serves ``shards``; undeclared on close or loss of the process."""
    return session.liveliness().declare_token(keys.detector_alive_key(instance, env, n_shards, shards))


def declare_component(session: zenoh.Session, component: str, instance: str):
    return session.liveliness().declare_token(keys.alive_key(component, instance))


def alive_keys(session: zenoh.Session, keyexpr: str = keys.ALIVE_ALL, timeout_s: float = 2.0) -> list[str]:
    """The liveliness tokens alive now under ``keyexpr``."""
    found = []
    for reply in session.liveliness().get(keyexpr, timeout=timeout_s):
        if reply.ok is not None:
            found.append(str(reply.ok.key_expr))
    return found


def covered_shards(session: zenoh.Session, env: str, n_shards: int) -> set[int]:
    """Shards of ``env`` (sharded ``n_shards`` ways) that some live detector serves."""
    covered: set[int] = set()
    for key in alive_keys(session, keys.ALIVE_DETECTORS):
        parsed = keys.parse_detector_alive(key)
        if parsed and parsed[0] == env and parsed[1] == n_shards:
            covered |= parsed[2]
    return covered


def wait_for_detectors(session: zenoh.Session, env: str, n_shards: int, timeout_s: float) -> set[int]:
    """Waits until live detectors cover every shard; returns the shards still uncovered (empty = all)."""
    deadline = time.monotonic() + timeout_s
    while True:
        missing = set(range(n_shards)) - covered_shards(session, env, n_shards)
        if not missing or time.monotonic() >= deadline:
            return missing
        time.sleep(0.05)


class CoverageWatch:
    """Which shards of ``env`` have no live detector, checked when a detector's token disappears.

    A publisher asks :meth:`hold` before each record: while the record's shard is uncovered (its detector
    died and no replacement is up yet) it waits, up to ``hold_s``, instead of sending into the void.
    ``uncovered_sent`` counts records that went out uncovered anyway, so a loss is never silent. The
    liveliness subscriber only raises the alarm; coverage itself is asked of the router (a liveliness
    query), because token events arrive on their own thread in no useful order.
    """

    def __init__(self, session: zenoh.Session, env: str, n_shards: int, hold_s: float, say=print):
        self.session, self.env, self.n_shards, self.hold_s, self.say = session, env, n_shards, hold_s, say
        self.uncovered_sent = 0
        self.on_in_flight = None  # optional callable(shard, episodes): the episodes named below, for a sent log
        self._given_up: set[int] = set()  # shards held for hold_s in vain: sent (and counted) until covered
        self._checked = 0.0
        self.uncovered: frozenset[int] = frozenset()
        self._confirmed: frozenset[int] = frozenset(range(n_shards))  # as of the last query
        self._recent: dict[int, dict[int, float]] = {s: {} for s in range(n_shards)}  # shard -> episode -> sent
        # history=True: without it Zenoh does not tell of the loss of tokens declared before this subscriber
        self._sub = session.liveliness().declare_subscriber(keys.ALIVE_DETECTORS, self._on_token, history=True)
        self._refresh()

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self.uncovered = frozenset(range(self.n_shards))  # suspect all: the next record checks

    def sent(self, shard: int, episode: int) -> None:
        """Notes a record just sent: if its shard's detector turns out dead, the episode is named."""
        recent = self._recent[shard]
        recent[episode] = time.monotonic()
        if len(recent) > 256:  # keep the last second's worth
            cut = time.monotonic() - 1.0
            for e in [e for e, t in recent.items() if t < cut]:
                del recent[e]

    def _refresh(self) -> None:
        self._checked = now = time.monotonic()
        self.uncovered = frozenset(set(range(self.n_shards)) - covered_shards(self.session, self.env, self.n_shards))
        self._given_up &= self.uncovered
        for shard in sorted(self.uncovered - self._confirmed):
            # Records sent between the detector's death and this check went nowhere: name their episodes.
            hit = sorted(e for e, t in self._recent[shard].items() if t > now - 1.0)
            if hit:
                self.say(f"shard {shard} lost its detector with episodes {', '.join(map(str, hit))} in flight: "
                         "their last records before this may be unjudged")
                if self.on_in_flight is not None:
                    self.on_in_flight(shard, hit)
            self._recent[shard].clear()
        self._confirmed = self.uncovered

    def hold(self, shard: int) -> None:
        """Returns once ``shard`` is covered, or after ``hold_s`` (then the record is counted as uncovered)."""
        if shard not in self.uncovered:
            return
        if shard in self._given_up:
            if time.monotonic() - self._checked < 1.0:
                self.uncovered_sent += 1
                return
            self._refresh()  # at most once a second while sending uncovered
            if shard in self._given_up:
                self.uncovered_sent += 1
            return
        self._refresh()
        if shard not in self.uncovered:
            return
        self.say(f"shard {shard} has no live detector; holding up to {self.hold_s:g} s")
        deadline = time.monotonic() + self.hold_s
        while shard in self.uncovered and time.monotonic() < deadline:
            time.sleep(0.05)
            self._refresh()
        if shard in self.uncovered:
            self._given_up.add(shard)
            self.uncovered_sent += 1
            self.say(f"shard {shard} still has no detector; sending anyway, counting what goes out uncovered")
        else:
            self.say(f"shard {shard} covered again; carrying on")

    def close(self) -> None:
        with contextlib.suppress(Exception):  # closing twice, or the session already gone
            self._sub.undeclare()
