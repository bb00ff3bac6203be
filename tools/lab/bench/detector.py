"""Live detector benchmark: sustained steps/s through one `marlguard detect` process, and publish-to-verdict
latency at paced loads, beside raw Zenoh loopback throughput with the same payload (the ceiling).

This process stands in for the generator and for whoever reads verdicts: it publishes real episodes of the
shipped team (a mix of clean and randomly-timed 25 % episodes, step-major across all concurrent episodes,
as `marlguard generate` does, without the truth records a production detector never reads) to a `marlguard router` child, and times every verdict that the detector child
sends back. Latency = verdict received here - step sent from here (the verdict's own delivery included).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from marlguard.streams.codec.message import decode_message
from marlguard.streams.records import Step, Truth
from marlguard.streams.seeds import seed_range
from marlguard.streams.transport import alive, keys
from marlguard.streams.transport.publish import RecordPublisher
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.tools.lab.procs import child


@dataclass
class LiveResult:
    steps: int
    verdicts: int
    steps_per_s: float
    p50_ms: float
    p99_ms: float
    sent: dict = field(default_factory=dict, repr=False)  # (run, episode, t) -> when its step was sent (ns)
    t0_ns: int = 0  # when publishing began
    received: dict = field(default_factory=dict, repr=False)  # (run, episode, t) -> when its verdict arrived (ns)


def bench_records(env: str, concurrent: int, rounds: int, seed: int) -> list:
    """Live-ordered records of ``rounds`` x ``concurrent`` episodes, ``concurrent`` open at a time: half of
    them clean, half randomly-timed at 25 %, two runs interleaved step-major as two generators would be."""
    from marlguard.generator.attacks import make_attack
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.generator.rollout.loop import RolloutConfig, rollout

    team = load_shipped(env)
    half = concurrent // 2
    runs = []
    for k, attack in enumerate((None, make_attack("random", 0.25))):
        cfg = RolloutConfig(episodes=half * rounds, seed=seed + k * half * rounds, batch=half, run=f"bench{k}")
        runs.append([list(batch.live_records()) for batch in rollout(team, attack, cfg)])
    records = [r for clean, attacked in zip(*runs, strict=True) for pair in zip(clean, attacked, strict=True) for r in pair]
    # no truth records: the detector does not subscribe to them, and encoding them here would only hold
    # this process's GIL while verdicts wait to be timed
    return [r for r in records if not isinstance(r, Truth)]


class VerdictSink:
    """Collects every verdict message with its arrival time; decodes after the run (keeps the callback cheap)."""

    def __init__(self, sess, env: str):
        self.raw: list[tuple[int, bytes]] = []
        self.sub = sess.declare_subscriber(keys.env_keyexpr(env, "verdict"), self._on)

    def _on(self, sample) -> None:
        self.raw.append((time.time_ns(), sample.payload.to_bytes()))

    def verdict_times(self) -> dict[tuple[str, int, int], int]:
        out = {}
        for at, payload in self.raw:
            for v in decode_message(payload):
                out[v.run, v.episode, v.t] = at
        return out

    def close(self) -> None:
        self.sub.undeclare()


def publish_paced(pub: RecordPublisher, records: list, steps_per_s: float, per_message: bool = False) -> dict[tuple, int]:
    """Publishes ``records`` step-major, one message per step round (``per_message``: one message per record,
    each step stamped as it goes), pacing to ``steps_per_s`` (0 = flat out); returns the send time of every step."""
    sent, pending, period = {}, [], 1.0 / steps_per_s if steps_per_s else 0.0
    start, n_steps = time.perf_counter(), 0

    def flush():
        if per_message:
            _publish_each(pub, pending, sent)
            return
        now = time.time_ns()
        pub.publish_many(pending)
        for r in pending:
            if isinstance(r, Step):
                sent[r.run, r.episode, r.t] = now
        pending.clear()

    last_kind = None
    for r in records:
        kind = (type(r), r.t) if isinstance(r, Step) else type(r)  # a round = every episode's step t
        if kind != last_kind and pending:
            flush()
            if period:
                delay = start + n_steps * period - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
        pending.append(r)
        n_steps += isinstance(r, Step)
        last_kind = kind
    flush()
    return sent


def _publish_each(pub, pending: list, sent: dict) -> None:
    """One message per record, each step stamped just before its own put."""
    for r in pending:
        if isinstance(r, Step):
            sent[r.run, r.episode, r.t] = time.time_ns()
        pub.publish(r)
    pending.clear()


def run_live(sess, env: str, records: list, steps_per_s: float, run_tag: str, timeout_s: float = 120.0,
             per_message: bool = False) -> LiveResult:
    """Publishes ``records`` (their runs tagged ``run_tag``) at ``steps_per_s`` (``per_message``: one record
    a message) and times every verdict."""
    records = [_retag(r, run_tag) for r in records]
    sink = VerdictSink(sess, env)
    pub = RecordPublisher(sess, env, "bench0" + run_tag, 1)
    pub2 = RecordPublisher(sess, env, "bench1" + run_tag, 1)
    both = _Both(pub, pub2)
    pub.wait_for_subscribers(10.0)
    pub2.wait_for_subscribers(10.0)
    t0 = time.time_ns()
    sent = publish_paced(both, records, steps_per_s, per_message)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        n = sum(len(p) for _, p in sink.raw)  # cheap progress test: bytes, then count exactly below
        time.sleep(0.2)
        if n == sum(len(p) for _, p in sink.raw) and sink.raw:
            got = sink.verdict_times()
            if len(got) >= len(sent) or time.monotonic() > deadline - 1:
                break
    got = sink.verdict_times()
    sink.close()
    pub.close()
    pub2.close()
    lat = np.array([(got[k] - s) / 1e6 for k, s in sent.items() if k in got])
    end = max(got.values()) if got else t0
    rate = len(got) / max((end - t0) / 1e9, 1e-9)
    p50, p99 = (np.percentile(lat, 50), np.percentile(lat, 99)) if len(lat) else (float("nan"),) * 2
    return LiveResult(len(sent), len(got), rate, float(p50), float(p99), sent, t0, got)


class _Both:
    """Routes each record to the publisher of its run (the bench's two runs)."""

    def __init__(self, *pubs):
        self.by_run = {p.run: p for p in pubs}

    def publish(self, record) -> None:
        self.by_run[record.run].publish(record)

    def publish_many(self, records) -> None:
        for run, pub in self.by_run.items():
            mine = [r for r in records if r.run == run]
            if mine:
                pub.publish_many(mine)


def _retag(r, tag: str):
    from dataclasses import replace

    return replace(r, run=r.run + tag) if hasattr(r, "run") else r


def raw_ceiling(sess, payload: bytes, n: int) -> float:
    """Messages/s of raw Zenoh puts of ``payload`` from this process back to this process via the router."""
    got, done = [], threading.Event()

    def on(_s):
        got.append(time.perf_counter())
        if len(got) == n:
            done.set()

    key = "marlguard/bench/raw"  # outside every detector's subscription
    sub = sess.declare_subscriber(key, on)
    import zenoh

    pub = sess.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    while not pub.matching_status.matching:
        time.sleep(0.01)
    t0 = time.perf_counter()
    for _ in range(n):
        pub.put(payload)
    done.wait(30)
    sub.undeclare()
    pub.undeclare()
    return len(got) / max((got[-1] if got else t0) - t0, 1e-9)


def run_detector_bench(endpoint: str, quick: bool = False, env: str = "spread") -> None:
    from marlguard.streams.codec.frame import encode

    rounds = 4 if quick else 16
    loads = (1_000, 5_000) if quick else (1_000, 5_000, 10_000, 20_000)
    sets = {c: bench_records(env, c, rounds * 128 // c, seed=seed_range("demo/bench_live").start) for c in (128, 64)}
    warm = bench_records(env, 128, 1, seed=seed_range("demo/bench_warmup").start)
    step = next(r for r in warm if isinstance(r, Step))
    recordings = tempfile.mkdtemp(prefix="marlguard-bench-rrd-")
    detector = ("detect", "--connect", endpoint, "--env", env, "--status-every", "3600", "--rerun-dir", recordings)
    # the detector stops its recorder (`marlguard record`) on exit, after the recorder has written what ended
    with child("router", "--listen", endpoint, stdout=sys.stderr), child(*detector, stderr=sys.stderr,
                                                                          stop_timeout_s=40.0), \
            session(SessionSettings(connect=[endpoint])) as sess:
        if alive.wait_for_detectors(sess, env, 1, 60.0):
            print("bench: the detector did not come up", file=sys.stderr)
            return
        ceiling = raw_ceiling(sess, encode(step), 30_000 if quick else 100_000)
        run_live(sess, env, warm, 0, "w")  # first batches pay for torch's and Zenoh's warm-up
        rows = [("flat out", 128, run_live(sess, env, sets[128], 0, "f"))]
        rows += [(f"paced {load:,}/s", c, run_live(sess, env, sets[c], load, f"p{load}c{c}"))
                 for load in loads for c in ((128, 64) if load == 5_000 else (128,))]
        # a publisher that sends one record per message (each step its own put), as `marlguard synth` does
        rows += [(f"{name}, 1 record/msg", 128, run_live(sess, env, sets[128], load, f"m{load}", per_message=True))
                 for name, load in (("flat out", 0), ("paced 5,000/s", 5_000), ("paced 20,000/s", 20_000))]
    n_rrd = len(list(Path(recordings).glob("*.rrd")))
    shutil.rmtree(recordings, ignore_errors=True)
    print(f"detector: one `marlguard detect` process, shipped {env} model set, its recorder beside it "
          f"(`marlguard record`, {n_rrd} recordings written), "
          f"{rows[0][2].steps} steps per row, router on loopback")
    print(f"  {'load':22s} {'episodes':>8s} {'steps/s':>10s} {'verdicts':>9s} {'of steps':>9s} {'p50 ms':>8s} {'p99 ms':>8s}")
    print(f"  {'raw Zenoh, 1 step/msg':22s} {'':>8s} {ceiling:10,.0f}   (the ceiling: messages/s, this process to itself)")
    for name, concurrent, r in rows:
        print(f"  {name:22s} {concurrent:8d} {r.steps_per_s:10,.0f} {r.verdicts:9d} {r.verdicts / r.steps:9.0%} "
              f"{r.p50_ms:8.1f} {r.p99_ms:8.1f}")
