"""The chaos soak's generator: paced synthetic episodes (tools/lab/synthetic.py) with a sent log.

Synthetic, not a trained team: the soak tests the wire and the processes, not the agents, and a team's
rollout could not reach thousands of steps a second on a shared 2-core machine; the records go out through
the same RecordPublisher as `marlguard generate`'s. Steps are paced at ``rate`` a second (a schedule; after a
hold at most CATCH_UP_S of it is caught up, faster); each record is named in the sent log once it is out (sent_log.py).
"""

from __future__ import annotations

import time

from marlguard.streams.transport.publish import RecordPublisher
from marlguard.tools.lab.chaos.sent_log import SentLog
from marlguard.tools.lab.synthetic import synthetic_episode

CATCH_UP_S = 1.0  # the most schedule a hold leaves to catch up (steps sent faster than ``rate`` afterwards)


def publish_logged(pub: RecordPublisher, env: str, log: SentLog, rate: float, episodes: int, steps: int = 25,
                   seed: int = 0, execution: str | None = None) -> int:
    """Publishes ``episodes`` episodes (until interrupted, for a large count); returns the steps sent."""
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION

    if pub.coverage is not None:
        pub.coverage.on_in_flight = lambda shard, eps: [log.write("f", e) for e in eps]
    period, sent = 1.0 / rate, 0
    next_at = time.perf_counter()
    for e in range(episodes):
        begin, pairs, end = synthetic_episode(env, pub.run, e, seed + e, steps, pub.n_shards,
                                              execution=execution or DEFAULT_EXECUTION)
        pub.publish(begin)
        log.write("b", e, time.time_ns())
        for step, _ in pairs:
            before = _uncovered(pub)
            pub.publish(step)
            log.write("u" if _uncovered(pub) > before else "s", e, step.t)
            sent += 1
            now = time.perf_counter()
            next_at = max(next_at + period, now - CATCH_UP_S)  # after a hold: catch up at most CATCH_UP_S
            time.sleep(max(0.0, next_at - now))
        pub.publish(end)
        log.write("e", e)
    return sent


def _uncovered(pub: RecordPublisher) -> int:
    return 0 if pub.coverage is None else pub.coverage.uncovered_sent
