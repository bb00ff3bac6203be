"""Streams benchmark: codec cost per record, and steps/s through a router between two processes.

The ceiling is raw Zenoh with payloads of the same size, measured in the same run: the marlguard path adds
encoding in the publisher and decoding, validation and queueing in the subscriber.
"""

from __future__ import annotations

import sys
import threading
import time

import zenoh

from marlguard.streams.codec.frame import decode, encode
from marlguard.streams.transport import keys
from marlguard.streams.transport.advanced import PLAIN, RECOVERY
from marlguard.streams.transport.publish import RecordPublisher, stamp
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from marlguard.tools.lab.procs import child
from marlguard.tools.lab.synthetic import synthetic_episode


def codec_costs(env: str, reps: int) -> tuple[float, float, int]:
    """Microseconds to encode and to decode one step record of ``env``, and its size in bytes."""
    _, pairs, _ = synthetic_episode(env, "bench", 0, 0)
    steps = [s for s, _ in pairs]
    payloads = [encode(s) for s in steps]
    t0 = time.perf_counter()
    for i in range(reps):
        encode(steps[i % len(steps)])
    t1 = time.perf_counter()
    for i in range(reps):
        decode(payloads[i % len(payloads)])
    t2 = time.perf_counter()
    return (t1 - t0) / reps * 1e6, (t2 - t1) / reps * 1e6, len(payloads[0])


def publish_main(endpoint: str, mode: str, n: int) -> None:
    """Child process: publishes ``n`` step records (``records``, or ``recovered`` from zenoh.ext's cached
    publishers; ``...batched``: 128 a message) or same-size raw payloads (``raw``)."""
    _, pairs, _ = synthetic_episode("spread", "bench", 0, 0)
    with session(SessionSettings(connect=[endpoint])) as sess:
        if mode == "raw":
            payload = encode(pairs[0][0])
            pub = sess.declare_publisher(keys.stream_key("spread", 0, "bench", "step"),
                                         congestion_control=zenoh.CongestionControl.BLOCK)
            while not pub.matching_status.matching:
                time.sleep(0.01)
            for _ in range(n):
                pub.put(payload, attachment=stamp())
            for _ in sess.liveliness().get(keys.ALIVE_ALL, timeout=2.0):
                pass
            pub.undeclare()
            return
        recovery = RECOVERY if mode.startswith("recovered") else PLAIN
        with RecordPublisher(sess, "spread", "bench", 1, kinds=("step",), recovery=recovery) as rp:
            rp.wait_for_subscribers(10.0)
            steps = [s for s, _ in pairs]
            if mode.endswith("batched"):  # rounds of 128 steps, as a generator with 128 concurrent episodes sends them
                for i in range(0, n, 128):
                    rp.publish_many([steps[(i + k) % len(steps)] for k in range(min(128, n - i))])
                return
            for i in range(n):
                rp.publish(steps[i % len(steps)])


def _count_raw(sess, n: int, timeout: float) -> float:
    done, times = threading.Event(), []

    def on_sample(_sample):
        times.append(time.perf_counter())
        if len(times) == n:
            done.set()

    sub = sess.declare_subscriber(keys.stream_key("spread", 0, "bench", "step"), on_sample)
    yield_ready = True
    yield yield_ready
    done.wait(timeout)
    sub.undeclare()
    yield len(times) / (times[-1] - times[0]) if len(times) > 1 else 0.0, len(times)


def _count_records(sess, n: int, timeout: float, recovery=PLAIN):
    with RecordSubscriber(sess, [keys.env_keyexpr("spread", "step")], "bench", "bench", recovery=recovery) as sub:
        yield True
        got, first, last = 0, None, None
        deadline = time.monotonic() + timeout
        while got < n and time.monotonic() < deadline:
            batch = sub.get_batch(timeout_s=0.5)
            if batch:
                last = time.perf_counter()
                first = first or last
                got += len(batch)
        yield (got / (last - first) if got > 1 else 0.0), got


def through_router(endpoint: str, mode: str, n: int) -> tuple[float, int]:
    """Steps/s received in this process from a publisher child, through the router."""
    with session(SessionSettings(connect=[endpoint])) as sess:
        if mode == "raw":
            counter = _count_raw(sess, n, timeout=120.0)
        else:
            counter = _count_records(sess, n, 120.0, RECOVERY if mode.startswith("recovered") else PLAIN)
        next(counter)
        with child("bench-publish", endpoint, mode, str(n)) as proc:
            rate, got = next(counter)
            proc.wait(timeout=30)
    return rate, got


def run_streams_bench(endpoint: str, quick: bool = False) -> None:
    reps, n = (5_000, 50_000) if quick else (50_000, 200_000)
    print("streams: codec cost per step record (this process)")
    print(f"  {'env':10s} {'bytes':>6s} {'encode us':>10s} {'decode us':>10s}")
    for env in ("spread", "deception"):
        enc, dec, size = codec_costs(env, reps)
        print(f"  {env:10s} {size:6d} {enc:10.1f} {dec:10.1f}")
    with child("router", "--listen", endpoint, stdout=sys.stderr):
        time.sleep(0.5)
        raw, raw_got = through_router(endpoint, "raw", n)
        rec, rec_got = through_router(endpoint, "records", n)
        many, many_got = through_router(endpoint, "batched", n)
        ext, ext_got = through_router(endpoint, "recovered", n)
        ext_many, ext_many_got = through_router(endpoint, "recovered-batched", n)
    print(f"streams: {n} spread steps, publisher process -> marlguard router -> subscriber process")
    print(f"  {'path':44s} {'steps/s':>10s} {'received':>9s} {'of ceiling':>10s}")
    print(f"  {'raw Zenoh, same payload size (ceiling)':44s} {raw:10,.0f} {raw_got:9d} {'100%':>10s}")
    print(f"  {'marlguard: encode + publish, decode + queue':44s} {rec:10,.0f} {rec_got:9d} {rec / raw:10.0%}")
    print(f"  {'marlguard, 128 steps a message':44s} {many:10,.0f} {many_got:9d} {many / raw:10.0%}")
    print(f"  {'marlguard with zenoh.ext recovery':44s} {ext:10,.0f} {ext_got:9d} {ext / raw:10.0%}")
    print(f"  {'with recovery, 128 steps a message':44s} {ext_many:10,.0f} {ext_many_got:9d} {ext_many / raw:10.0%}")
