"""`marlguard demo`: the whole live path on the embedded default.

For now (foundation): an in-process router, a synthetic publisher in a child process and a subscriber
that prints what it receives. The generator and detector issues replace the publisher and subscriber
with trained teams, attacks and the live detector.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time

from marlguard.streams import keys
from marlguard.streams.records import End, Step, Truth
from marlguard.streams.session import DEFAULT_ENDPOINT, SessionSettings, router_settings, session
from marlguard.streams.subscribe import RecordSubscriber

from .procs import child


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the live path end to end on the embedded router (about a minute)",
                       description="Starts a Zenoh router in this process, publishes episodes from a child "
                       "process and prints what a subscriber receives, then a summary.")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, metavar="EP", help=f"router endpoint (default {DEFAULT_ENDPOINT})")
    p.add_argument("--env", default="spread", choices=["spread", "deception"])
    p.add_argument("--episodes", type=int, default=20, help="episodes to stream (default 20)")
    p.add_argument("--out", default="out/demo", metavar="DIR", help="output folder (default out/demo)")
    p.add_argument("--timeout", type=float, default=120.0, help="give up after this many seconds (default 120)")
    p.set_defaults(func=run)


def run(args) -> int:
    t0 = time.perf_counter()
    with session(router_settings(args.listen)):
        print(f"demo: router listening on {args.listen}", flush=True)
        client = SessionSettings(mode="client", connect=[args.listen])
        with session(client) as sess, RecordSubscriber(sess, [keys.env_keyexpr(args.env)], "demo", "demo") as sub:
            synth = ("synth", "--connect", args.listen, "--env", args.env, "--episodes", str(args.episodes),
                     "--shards", "4", "--run", "demo", "--seed", "1", "--rate", "2000")
            with child(*synth) as proc:
                counts = _print_until_done(sub, args.episodes, proc, args.timeout)
                _wait_quietly(proc, 10.0)
            rejects = dict(sub.rejects)
    elapsed = time.perf_counter() - t0
    print(f"demo: {counts['end']} episodes, {counts['step']} steps, {counts['overridden']} labelled attacked steps, "
          f"rejected payloads: {sum(rejects.values())}, in {elapsed:.1f} s")
    if counts["end"] != args.episodes:
        print(f"demo: error: expected {args.episodes} episodes, received {counts['end']}", file=sys.stderr)
        return 1
    return 0


def _wait_quietly(proc, timeout: float) -> None:
    """Lets the publisher finish draining before the router goes away."""
    with contextlib.suppress(subprocess.TimeoutExpired):  # still running: `child` terminates it
        proc.wait(timeout=timeout)


def _print_until_done(sub: RecordSubscriber, episodes: int, proc, timeout: float) -> dict:
    counts = {"end": 0, "step": 0, "overridden": 0}
    deadline = time.monotonic() + timeout
    while counts["end"] < episodes and time.monotonic() < deadline:
        got = sub.get(timeout_s=0.2)
        if got is None:
            if proc.poll() not in (None, 0):
                break
            continue
        rec = got.record
        if isinstance(rec, Step):
            counts["step"] += 1
        elif isinstance(rec, Truth):
            counts["overridden"] += rec.overridden
        elif isinstance(rec, End):
            counts["end"] += 1
            metric = ", ".join(f"{k} {v:.3f}" for k, v in rec.metrics.items())
            print(f"  episode {rec.episode:3d}: {rec.n_steps} steps, team return {rec.team_return:8.3f}, "
                  f"{metric}, attack rate {rec.attack_rate:.2f}", flush=True)
    return counts
