"""`marlguard synth`: publishes synthetic episodes (random but valid records, tools/lab/synthetic.py) to
exercise the wire without a team."""

from __future__ import annotations

import sys
import time

from marlguard.streams.transport.publish import RecordPublisher
from marlguard.streams.transport.session import session
from marlguard.tools.lab.synthetic import publish_episodes


def add_parser(sub) -> None:
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION, EXECUTIONS
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("synth", help="publish synthetic episodes (tests the wire, not the agents)",
                       description="Publishes random but valid episodes (begin, step + truth, end) over Zenoh; "
                       "odd episodes carry synthetic attack labels.")
    add_zenoh_flags(p)
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--episodes", type=int, default=10, help="episodes to publish (default 10)")
    p.add_argument("--steps", type=int, default=25, help="steps per episode (default 25)")
    p.add_argument("--shards", type=int, default=1, help="shard count S; episode e goes to shard e mod S")
    p.add_argument("--run", default="synth", help="run id (default synth)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=0.0, help="steps per second (default 0 = as fast as possible)")
    p.add_argument("--wait", type=float, default=10.0,
                   help="seconds to wait for a subscriber on every shard before publishing (default 10)")
    p.add_argument("--hold-detectors", type=float, default=0.0, metavar="S",
                   help="while a shard has no live detector, hold its records up to S seconds (default 0: off)")
    p.add_argument("--execution", choices=EXECUTIONS, default=DEFAULT_EXECUTION,
                   help="the execution mode the begins announce: sampled sends one-hot actions, soft probability "
                        f"vectors (default {DEFAULT_EXECUTION}, the generator's, which a detector's default set takes)")
    p.add_argument("--sent-log", metavar="FILE",
                   help="name every record in FILE once it is sent (tools/lab/chaos/sent_log.py; the chaos soak's "
                        "account of what a killed generator sent); steps only, no truth; Ctrl-C ends it cleanly")
    p.add_argument("--batch", type=int, default=16,
                   help="with --sent-log: episodes stepped together, a round of steps one message per shard (default 16)")
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.tools.commands.zenoh_flags import client_settings

    with session(client_settings(args)) as sess, RecordPublisher(sess, args.env, args.run, args.shards) as pub:
        if not pub.wait_for_subscribers(args.wait):
            print(f"marlguard synth: no subscriber on every shard after {args.wait:g} s; publishing anyway",
                  file=sys.stderr)
        if args.hold_detectors > 0:
            pub.hold_while_uncovered(args.hold_detectors, say=lambda m: print(f"marlguard synth: {m}", file=sys.stderr,
                                                                              flush=True))
        t0 = time.perf_counter()
        if args.sent_log:
            return _logged(args, pub)
        sent = publish_episodes(pub, args.env, args.run, args.episodes, args.steps, args.seed, args.rate,
                                execution=args.execution)
        pub.drain()
        if pub.coverage is not None and pub.coverage.uncovered_sent:
            print(f"marlguard synth: {pub.coverage.uncovered_sent} records went out while their shard had no live "
                  "detector", file=sys.stderr)
        print(f"marlguard synth: published {args.episodes} episodes ({sent} records) in "
              f"{time.perf_counter() - t0:.2f} s", flush=True)
    return 0


def _logged(args, pub) -> int:
    from marlguard.tools.lab.chaos.publisher import publish_logged
    from marlguard.tools.lab.chaos.sent_log import SentLog

    log = SentLog(args.sent_log)
    try:
        publish_logged(pub, args.env, log, args.rate or 1e9, args.episodes, args.steps, args.seed, args.execution,
                       batch=args.batch)
    except KeyboardInterrupt:
        pass
    finally:
        log.close()
    print(f"marlguard synth: published {pub.sent} records of run {args.run} (sent log {args.sent_log})", flush=True)
    return 0
