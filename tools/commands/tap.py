"""`marlguard tap`: record a live stream into a Parquet dataset."""

from __future__ import annotations

import sys
import time

from marlguard.streams.datasets.dataset import check_writable
from marlguard.streams.datasets.tap import Tap
from marlguard.streams.progress import progress_bar
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import session
from marlguard.streams.transport.subscribe import RecordSubscriber


def add_parser(sub) -> None:
    from marlguard.tools.commands.zenoh_flags import add_zenoh_flags

    p = sub.add_parser("tap", help="record a live stream to a Parquet dataset",
                       description="Subscribes to the generator's streams and writes every complete episode "
                       "(steps with their truth labels) to a Parquet dataset. Stops after --episodes complete "
                       "episodes, after --idle seconds without data, or on Ctrl-C; in every case it writes "
                       "what it has and reports what was incomplete or rejected. Malformed payloads are "
                       "counted, reported on the diagnostics key and never written.")
    add_zenoh_flags(p)
    p.add_argument("--env", default="spread", choices=["spread", "deception"], help="environment (default spread)")
    p.add_argument("--key", metavar="KEYEXPR", default=None,
                   help="key expression to record (default: every run of --env, marlguard/v1/<env>/*/*/*)")
    p.add_argument("--out", required=True, metavar="DIR", help="dataset folder to write (streams/DATASET.md)")
    p.add_argument("--episodes", type=int, default=0, help="stop after this many complete episodes (0 = no limit)")
    p.add_argument("--idle", type=float, default=0.0, help="stop after this many seconds without data (0 = never)")
    p.add_argument("--no-truth", action="store_true", help="record steps without truth labels (production streams)")
    p.set_defaults(func=run)


def run(args) -> int:
    from marlguard.tools.commands.zenoh_flags import client_settings

    keyexpr = args.key or keys.env_keyexpr(args.env)
    check_writable(args.out)
    tap = Tap(args.out, args.env, with_truth=not args.no_truth)
    bar = progress_bar(args.episodes or None, "tap", "ep")
    rejects, reached_limit = {}, False
    try:
        with session(client_settings(args)) as sess, RecordSubscriber(sess, [keyexpr], "tap", "tap") as sub:
            print(f"marlguard tap: recording {keyexpr} to {args.out}", file=sys.stderr, flush=True)
            try:
                reached_limit = _consume(tap, sub, bar, args)
            finally:
                rejects = dict(sub.rejects)
    except KeyboardInterrupt:
        print("marlguard tap: interrupted; writing what arrived", file=sys.stderr)
    except BaseException:
        tap.abort()
        raise
    finally:
        bar.close()
    # Stopped by --episodes, later episodes in flight are not part of the recording; stopped otherwise,
    # unfinished episodes are written and listed as incomplete.
    report = tap.finish(keep_incomplete=not reached_limit)
    report.rejects.update(rejects)
    for line in report.lines():
        print(f"marlguard tap: {line}", file=sys.stderr)
    if report.rows:
        print(f"marlguard tap: wrote {args.out}", flush=True)
    else:
        print("marlguard tap: nothing arrived; no file written", file=sys.stderr)
    return 0


def _consume(tap: Tap, sub: RecordSubscriber, bar, args) -> bool:
    """Feeds the tap until the episode limit (returns True) or the idle timeout (returns False)."""
    last = time.monotonic()
    while not args.episodes or tap.complete < args.episodes:
        got = sub.get(timeout_s=0.2)
        if got is None:
            if args.idle and time.monotonic() - last > args.idle:
                return False
            continue
        last = time.monotonic()
        before = tap.complete
        tap.add(got.record)
        bar.update(tap.complete - before)
    return True
