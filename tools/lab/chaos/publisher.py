"""The chaos soak's generator: synthetic episodes (tools/lab/synthetic.py) in lockstep batches, with a sent log.

Synthetic, not a trained team: the soak tests the wire and the processes, not the agents, and a team's
rollout cannot reach thousands of steps a second on a shared 2-core machine. The traffic has the shape of
`marlguard generate`'s: ``batch`` episodes step together and each round (step t of all of them) goes out as
one message per shard through the same RecordPublisher. Making a synthetic episode costs ~4 ms, more than
sending it, so ``pool`` episodes are made once and sent again under new episode ids. Rounds are paced to
``rate`` steps a second (a schedule; after a hold at most CATCH_UP_S of it is caught up, faster); each
record is named in the sent log once it is out (sent_log.py).
"""

from __future__ import annotations

import dataclasses
import time

from marlguard.streams.transport import keys
from marlguard.streams.transport.publish import RecordPublisher
from marlguard.tools.lab.chaos.sent_log import SentLog
from marlguard.tools.lab.synthetic import synthetic_episode

CATCH_UP_S = 1.0  # the most schedule a hold leaves to catch up (steps sent faster than ``rate`` afterwards)


def publish_logged(pub: RecordPublisher, env: str, log: SentLog, rate: float, episodes: int, steps: int = 25,
                   seed: int = 0, execution: str | None = None, batch: int = 8, pool: int = 64) -> None:
    """Publishes ``episodes`` episodes, ``batch`` at a time (until interrupted, for a large count)."""
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION

    if pub.coverage is not None:
        pub.coverage.on_in_flight = lambda shard, eps: log.write_many([("f", e) for e in eps])
    made = [synthetic_episode(env, pub.run, k, seed + k, steps, pub.n_shards, execution=execution or DEFAULT_EXECUTION)
            for k in range(pool)]
    period = batch / rate
    next_at = time.perf_counter()
    for e0 in range(0, episodes, batch):
        group = [_renumbered(made[e % pool], e) for e in range(e0, min(e0 + batch, episodes))]
        pub.publish_many([begin for begin, _, _ in group])
        now_ns = time.time_ns()
        log.write_many([("b", begin.episode, now_ns) for begin, _, _ in group])
        for t in range(steps):
            _round(pub, log, [pairs[t] for _, pairs, _ in group])
            now = time.perf_counter()
            next_at = max(next_at + period, now - CATCH_UP_S)
            time.sleep(max(0.0, next_at - now))
        pub.publish_many([end for _, _, end in group])
        log.write_many([("e", end.episode) for _, _, end in group])


def _round(pub: RecordPublisher, log: SentLog, step_records: list) -> None:
    """Step t of every episode of the batch, one shard at a time: a step is logged ``u`` when its shard's
    records went out with no live detector (the publisher's coverage count rose), else ``s``."""
    by_shard: dict[int, list] = {}
    for rec in step_records:
        by_shard.setdefault(keys.shard_of(rec.episode, pub.n_shards), []).append(rec)
    for mine in by_shard.values():
        before = _uncovered(pub)
        pub.publish_many(mine)
        tag = "u" if _uncovered(pub) > before else "s"
        log.write_many([(tag, rec.episode, rec.t) for rec in mine])


def _renumbered(episode, e: int):
    """One made episode (begin, [(step, truth)], end) as episode ``e`` (steps only: no truth is sent)."""
    begin, pairs, end = episode
    return (dataclasses.replace(begin, episode=e), [dataclasses.replace(s, episode=e) for s, _ in pairs],
            dataclasses.replace(end, episode=e))


def _uncovered(pub: RecordPublisher) -> int:
    return 0 if pub.coverage is None else pub.coverage.uncovered_sent
