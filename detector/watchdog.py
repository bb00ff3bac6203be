"""Closing episodes whose generator went away: nothing is left open, and nothing closes silently.

An episode is closed as incomplete when (a) the liveliness token of its run's generator disappears (the
process was killed or lost its router: seen within ~10 ms of a kill on loopback), or (b) no step of it
arrived for ``timeout_s`` seconds (a generator that hangs keeps its token). Each closure is reported on
the diagnostics key with reason ``incomplete`` and the cause; the verdicts already sent stay valid.
"""

from __future__ import annotations

import collections
import contextlib
import time

import zenoh

from marlguard.streams import keys


class EpisodeWatchdog:
    """Tells the service which open episodes to close, and why; polled from the service's loop."""

    def __init__(self, session: zenoh.Session, timeout_s: float = 30.0):
        self.timeout_s = timeout_s
        self._lost: collections.deque[tuple[str, int]] = collections.deque()  # (run, when its token went)
        self._waiting: list[tuple[str, int]] = []  # lost runs whose earlier records are still queued
        self._seen: dict[tuple[str, int], tuple[int, float]] = {}  # episode -> (next_t, since when)
        self._sub = session.liveliness().declare_subscriber(keys.ALIVE_GENERATORS, self._on_token)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:  # runs on Zenoh's thread: record and go
            self._lost.append((str(sample.key_expr).rsplit("/", 1)[-1], time.time_ns()))

    def due(self, open_episodes: dict, oldest_pending_ns: int | None) -> list[tuple[tuple[str, int], str]]:
        """(episode key, cause) of every open episode to close now.

        ``oldest_pending_ns``: receive time of the oldest record still queued (None: queue empty). A loss
        counts only once every record received before it has been handled (the end of an episode may sit
        in the queue behind a token's disappearance), and a timeout only while nothing is queued.
        """
        now = time.monotonic()
        while self._lost:
            self._waiting.append(self._lost.popleft())
        ready = [w for w in self._waiting if oldest_pending_ns is None or w[1] < oldest_pending_ns]
        self._waiting = [w for w in self._waiting if w not in ready]
        lost = {run for run, _ in ready}
        out = []
        for key, ep in open_episodes.items():
            if key[0] in lost:
                out.append((key, "its generator's liveliness token disappeared"))
                continue
            seen = self._seen.get(key)
            if seen is None or seen[0] != ep.next_t:
                self._seen[key] = (ep.next_t, now)
            elif oldest_pending_ns is None and now - seen[1] >= self.timeout_s:
                out.append((key, f"no step for {now - seen[1]:.0f} s"))
        for key in [k for k in self._seen if k not in open_episodes]:
            del self._seen[key]
        return out

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()


def reap_abandoned(service) -> int:
    """Closes the open episodes the watchdog names as incomplete, after flushing the verdicts in flight;
    reports each on the diagnostics key. Returns how many it closed."""
    from marlguard.streams.keys import shard_of, stream_key

    service.flush()
    closed = 0
    for (run, episode), cause in service.watchdog.due(service.tracker.open, service.sub.oldest_pending_ns()):
        ep = service.tracker.close(run, episode)
        if ep is None:
            continue
        seen, length = ep.next_t - ep.missing, ep.begin.episode_len
        service.stats.incomplete += 1
        key = stream_key(ep.begin.env, shard_of(episode, ep.begin.n_shards), run, "end")
        service.sub.reject("incomplete", key, f"episode {run}/{episode} closed incomplete with {seen} of {length} "
                           f"steps seen: {cause}")
        closed += 1
    return closed


def report_open_at_exit(service) -> int:
    """At shutdown: every episode still open is reported incomplete (its later steps will find no detector
    that knows it; a replacement rejects them as ``no_begin``, also reported)."""
    from marlguard.streams.keys import shard_of, stream_key

    n = 0
    for (run, episode), ep in list(service.tracker.open.items()):
        service.tracker.close(run, episode)
        service.stats.incomplete += 1
        key = stream_key(ep.begin.env, shard_of(episode, ep.begin.n_shards), run, "end")
        service.sub.reject("incomplete", key, f"episode {run}/{episode} left open with {ep.next_t - ep.missing} of "
                           f"{ep.begin.episode_len} steps seen: the detector stopped")
        n += 1
    return n
