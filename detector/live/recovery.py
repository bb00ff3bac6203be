"""What recovery (zenoh.ext history and miss recovery) gave the live detector, counted for its status.

``recovered[kind]``: records accepted (a begin opened, a step judged, an end closed its episode, a truth
label kept) whose message was sent while this detector could not have received it live: before its
subscription (history, e.g. the begins of a worker that takes over late) or while it had no router
(recovery after an outage); each would otherwise have been a gap, a ``no_begin`` or an incomplete episode
(streams/transport/reach.py). ``held``: steps and ends that arrived before their episode's begin and were
judged once it came (parking.py). ``stale``: recovered records this detector does not judge: history of
episodes that ended before it joined (begin and end both came from history), or whose begin is no longer
in the cache, and recovered copies of what it already had; not inputs of this detector, so counted apart,
never rejected; and, unless the service judges history steps (``ServiceConfig.history_steps``), steps sent
before this detector started: a replacement worker judges from its start on (the first step it judges carries
the gap), so what the worker it replaces judged gets no second verdict. What could not be recovered is counted
among the rejects: ``unrecovered`` (messages zenoh.ext reported lost) and the reasons the detector gives
anyway (``no_begin``, ``incomplete``, a step's ``gap``).

``unconfirmed``: episodes this detector left to the worker it replaces, whose end came from history too, so
that no later record of theirs reaches it: one that began and ended before it joined, or whose cached end
came without its begin (the begin left the cache). It cannot tell whether that worker judged their steps
(its verdicts are not cached; a worker killed with steps in its queue did not), so each is reported once, as a
Diagnostic of kind ``unconfirmed`` naming the episode (reason ``before_join`` or ``begin_gone``): a step no
detector judged is thus reported in every case, not only when the generator notes it in flight, and a reader
that has the verdicts (the chaos ledger) counts a judged step as judged all the same. What a worker never
receives at all (put while no worker served the shard and gone from the cache by the time one did) is
reported by no detector: the generator's in-flight note, or ``unrecovered`` when a miss is seen, is all
there is.

The status line carries ``recovered N (begin b, step s, end e, truth t)`` and, when non-zero,
``held H``, ``stale J`` and ``unconfirmed U``; a service that closes publishes the same figures once as a
Diagnostic of kind ``recovery`` (reason ``recovered``, ``count`` N, ``message`` ``begin=b step=s end=e
truth=t held=H stale=J unconfirmed=U``) on its diagnostics key.
"""

from __future__ import annotations

from collections import Counter

from marlguard.streams.records import End
from marlguard.streams.transport import keys
from marlguard.streams.transport.reach import HISTORY

KINDS = ("begin", "step", "end", "truth")


class RecoveryCounts:
    def __init__(self):
        self.recovered: Counter[str] = Counter()
        self.held = 0
        self.stale = 0
        self.unconfirmed = 0
        self.ends: dict[tuple[str, int], int] = {}  # episode -> how its queued end came (reach.py), when not live

    @property
    def total(self) -> int:
        return sum(self.recovered.values())

    def line(self) -> str:
        """The status line's part ('' while nothing was recovered, held or left out)."""
        if not (self.total or self.held or self.stale or self.unconfirmed):
            return ""
        parts = [f"recovered {self.total} (" + ", ".join(f"{k} {self.recovered[k]}" for k in KINDS) + ")"]
        if self.held:
            parts.append(f"held {self.held}")
        if self.stale:
            parts.append(f"stale {self.stale}")
        if self.unconfirmed:
            parts.append(f"unconfirmed {self.unconfirmed}")
        return " | ".join(parts)

    def message(self) -> str:
        """The ``recovery`` diagnostic's message."""
        return " ".join([*(f"{k}={self.recovered[k]}" for k in KINDS), f"held={self.held}",
                         f"stale={self.stale}", f"unconfirmed={self.unconfirmed}"])


def refused(service, got, err, hold: bool) -> None:
    """A record the tracker refused (``err``): held for its begin, counted stale, or rejected as before."""
    rec = got.record
    if err.reason == "no_begin":
        if hold and service.park.hold((rec.run, rec.episode), got):
            return
        if got.recovered == HISTORY:  # history of an episode whose begin this detector never had
            service.recovery.stale += 1
            if isinstance(rec, End):
                unconfirmed(service, got.key, rec.run, rec.episode, "begin_gone",
                            "ended before this detector joined, its begin no longer cached")
            return
    elif err.reason == "duplicate" and got.recovered:
        service.recovery.stale += 1
        return
    service.sub.reject(err.reason, got.key, str(err))


def closed_before_join(service, ep, recovered: int) -> bool:
    """Whether an episode closing now began and ended before this detector joined (both from history): then
    it is closed quietly, counted stale, neither ended nor incomplete here."""
    if recovered == HISTORY and ep.recovered == HISTORY:
        counts = service.recovery
        counts.recovered["begin"] -= 1  # counted when they came; they turned out to be stale
        counts.recovered["end"] -= 1
        counts.stale += 1
        b = ep.begin
        unconfirmed(service, keys.stream_key(b.env, keys.shard_of(b.episode, b.n_shards), b.run, "end"), b.run,
                    b.episode, "before_join", "began and ended before this detector joined")
        return True
    return False


def unconfirmed(service, key: str, run: str, episode: int, reason: str, what: str) -> None:
    """Reports an episode left to the worker this detector replaces (module docstring), once."""
    counts = service.recovery
    counts.unconfirmed += 1
    service.sub.report("unconfirmed", reason, key, f"episode {run}/{episode} {what}: its steps were left to the "
                       "worker this one replaces, not judged here; whether they were judged is not known",
                       counts.unconfirmed)


def report_recovery(service) -> None:
    """The ``recovery`` diagnostic, once, when the service closes (module docstring)."""
    counts = service.recovery
    service.sub.report("recovery", "recovered", service.sub.keyexprs[0] if service.sub.keyexprs else "",
                       counts.message(), counts.total)
