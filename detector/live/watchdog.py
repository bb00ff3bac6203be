"""Closing episodes whose generator went away: nothing is left open, and nothing closes silently.

An episode is closed as incomplete when (a) the liveliness token of its run's generator disappears (the
process was killed or lost its router: seen within ~10 ms of a kill on loopback), or (b) no step of it
arrived for ``timeout_s`` seconds (a generator that hangs keeps its token). Each closure is reported on
the diagnostics key with reason ``incomplete`` and the cause; the verdicts already sent stay valid.

While the detector itself has no router (streams/transport/reach.py) nothing is closed: every generator's
token vanishes with the router, and what the generator put meanwhile comes back through recovery once the
link does; both clocks (the grace and the timeout) count from the link's return.
"""

from __future__ import annotations

import collections
import contextlib
import time

import zenoh

from marlguard.streams.transport import keys


class EpisodeWatchdog:
    """Tells the service which open episodes to close, and why; polled from the service's loop.

    A lost token closes its run's episodes only after ``grace_s`` without progress: the token's
    disappearance travels on a thread of its own and can overtake the run's last records on the way in.
    """

    def __init__(self, session: zenoh.Session, timeout_s: float = 30.0, grace_s: float = 2.0):
        self.timeout_s, self.grace_s = timeout_s, grace_s
        self._events: collections.deque[tuple[str, bool, float]] = collections.deque()  # (run, alive, when)
        self._lost: dict[str, float] = {}  # run -> when its generator's token went
        self._seen: dict[tuple[str, int], tuple[int, float]] = {}  # episode -> (next_t, since when)
        self._sub = session.liveliness().declare_subscriber(keys.ALIVE_GENERATORS, self._on_token,
                                                            history=True)  # else no loss of earlier tokens

    def _on_token(self, sample: zenoh.Sample) -> None:
        run = str(sample.key_expr).rsplit("/", 1)[-1]  # runs on Zenoh's thread: record and go
        self._events.append((run, sample.kind != zenoh.SampleKind.DELETE, time.monotonic()))

    def due(self, open_episodes: dict, oldest_pending_ns: int | None,
            since: float = 0.0) -> list[tuple[tuple[str, int], str]]:
        """(episode key, cause) of every open episode to close now.

        ``oldest_pending_ns``: receive time of the oldest record still queued (None: queue empty); a
        timeout counts only while nothing is queued, so a lagging detector does not close live episodes.
        ``since``: time.monotonic() before which nothing counts (the end of this detector's last outage).
        """
        now = time.monotonic()
        while self._events:
            run, alive, when = self._events.popleft()
            if alive:
                self._lost.pop(run, None)  # back (a reconnect after a router restart)
            else:
                self._lost[run] = when
        out = []
        for key, ep in open_episodes.items():
            seen = self._seen.get(key)
            if seen is None or seen[0] != ep.next_t:
                seen = self._seen[key] = (ep.next_t, now)
            lost_at = self._lost.get(key[0])
            quiet = now - max(seen[1], since)
            if lost_at is not None and now - max(lost_at, seen[1], since) >= self.grace_s:
                out.append((key, "its generator's liveliness token disappeared"))
            elif oldest_pending_ns is None and quiet >= self.timeout_s:
                out.append((key, f"no step for {quiet:.0f} s"))
        for key in [k for k in self._seen if k not in open_episodes]:
            del self._seen[key]
        open_runs = {run for run, _ in open_episodes}
        for run in [r for r, when in self._lost.items() if r not in open_runs and now - when > 60.0]:
            del self._lost[run]
        return out

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()


def reap_abandoned(service) -> int:
    """Closes the open episodes the watchdog names as incomplete, after flushing the verdicts in flight;
    reports each on the diagnostics key. Returns how many it closed."""
    service.flush()
    reach = getattr(service.sub, "reach", None)
    if reach is not None and reach.offline:
        return 0
    closed = 0
    since = 0.0 if reach is None else reach.back_at
    for (run, episode), cause in service.watchdog.due(service.tracker.open, service.sub.oldest_pending_ns(), since):
        closed += _close_incomplete(service, run, episode, "closed incomplete", cause)
    return closed


def _close_incomplete(service, run: str, episode: int, what: str, cause: str) -> int:
    """Closes one open episode and reports it incomplete on the diagnostics key; 1 if it was open, else 0."""
    ep = service.tracker.close(run, episode)
    if ep is None:
        return 0
    service.stats.incomplete += 1
    service.mismatched.discard((run, episode))
    if service.online is not None:  # scored, never taught (online.py)
        service.online.end(ep, complete=False)
    seen = f"{ep.next_t - ep.missing} of {ep.begin.episode_len}"
    key = keys.stream_key(ep.begin.env, keys.shard_of(episode, ep.begin.n_shards), run, "end")
    service.sub.reject("incomplete", key, f"episode {run}/{episode} {what} with {seen} steps seen: {cause}")
    return 1


def report_open_at_exit(service) -> int:
    """At shutdown: every episode still open is reported incomplete (its later steps will find no detector
    that knows it; a replacement rejects them as ``no_begin``, also reported)."""
    return sum(_close_incomplete(service, run, episode, "left open", "the detector stopped")
               for run, episode in list(service.tracker.open))
