"""Two-lane detector benchmark: one `marlguard detect` process with a set of every registered model, its
verdicts (the fast lane) and its full lane's scores records timed at once, beside raw Zenoh in the same run.

The set is fitted here on a small dataset (clean + randomly-timed 50 % episodes of the shipped team, one
epoch for the networks): speed does not depend on how long a model trained. Its fast lane is the set's
primary and its sequential statistic's model (chosen by rank, as a shipped set's), the full lane every
other model. This process publishes the same step-major episodes as the detector benchmark and records when
each verdict and each scores row arrives: latency = arrival here - step sent from here. A full-lane row
counts once its step's scores record arrived; "of steps" says whether any was lost. Every configuration
runs in this one run, each in a fresh router and detector: the fast lane alone (``--lanes fast``) as the
baseline, with the generator's multi-frame messages and with one record per message, the latter also
through the old per-message decode (MARLGUARD_DECODE=per-message: no joining of queued one-step messages),
and both without two fixed delays (NO_WAITS: express publishers, no idle wait);
then both lanes with the full lane on a thread of the detector (``--full-lane thread``, the old path) and
in a process of its own (``--full-lane process``, `marlguard score-lane`). Last, in this process and
without Zenoh, how fast a lagging full lane catches up: 6,400 steps queued as micro-batches of 128, scored
as they are and joined up to 4,096 windows a call (full_lane.py).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from marlguard.streams.codec.message import decode_message
from marlguard.streams.seeds import seed_range
from marlguard.streams.transport import alive, keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.tools.lab.bench.detector import bench_records, raw_ceiling, run_live
from marlguard.tools.lab.procs import child


def fit_every_model(env: str, folder: Path, quick: bool) -> Path:
    """A model set of every registered model, fitted on a small set for timing only; returns its folder."""
    from marlguard.detector.models.registry import model_names
    from marlguard.detector.modelsets.training import FitConfig, fit_model_set
    from marlguard.tools.lab.bench.models import _dataset, _policy

    n = 60 if quick else 200
    train = [_dataset(folder, env, "lanes-clean", n, "none", 0.0, seed_range("demo/bench_models_clean").start),
             _dataset(folder, env, "lanes-random50", n, "random", 0.5, seed_range("demo/bench_models_attacked").start)]
    cfg = FitConfig(models=tuple(model_names()), epochs=1, policy=str(_policy(folder, env)))
    return fit_model_set(train, None, cfg).save(folder / "every-model-set")


class ScoresSink:
    """Every scores message with its arrival time; decoded after the run (keeps the callback cheap)."""

    def __init__(self, sess, env: str):
        self.raw: list[tuple[int, bytes]] = []
        self.sub = sess.declare_subscriber(keys.env_keyexpr(env, "scores"), self._on)

    def _on(self, sample) -> None:
        self.raw.append((time.time_ns(), sample.payload.to_bytes()))

    def row_times(self) -> tuple[dict[tuple[str, int, int], int], list[str]]:
        """(step -> arrival of its scores, the models named), the first arrival of a step standing."""
        out, models = {}, []
        for at, payload in list(self.raw):
            for rec in decode_message(payload):
                models = models or list(rec.scores)
                for episode, t in zip(rec.episode.tolist(), rec.t.tolist(), strict=True):
                    out.setdefault((rec.run, episode, t), at)
        return out, models

    def wait(self, want: int, quiet_s: float = 10.0, timeout_s: float = 300.0) -> None:
        """Until ``want`` rows are in, nothing came for ``quiet_s``, or ``timeout_s`` passed."""
        deadline, last, seen = time.monotonic() + timeout_s, time.monotonic(), 0
        while time.monotonic() < deadline and time.monotonic() - last < quiet_s:
            time.sleep(0.5)
            if len(self.raw) != seen:
                seen, last = len(self.raw), time.monotonic()
                if len(self.row_times()[0]) >= want:
                    return

    def close(self) -> None:
        self.sub.undeclare()


def _full_lane(sink: ScoresSink, result) -> tuple[int, float, float, float, int]:
    """(rows in, sustained rows/s, p50 ms, p99 ms, models) of the full lane for one load."""
    sink.wait(len(result.sent))
    got, models = sink.row_times()
    lat = np.array([(got[k] - s) / 1e6 for k, s in result.sent.items() if k in got])
    if not len(lat):
        return 0, float("nan"), float("nan"), float("nan"), len(models)
    rate = len(lat) / max((max(got.values()) - result.t0_ns) / 1e9, 1e-9)
    return len(lat), rate, float(np.percentile(lat, 50)), float(np.percentile(lat, 99)), len(models)


# the fast lane without two of its fixed delays (RESULTS.md, two lanes, lanes15b): express publishers, and no
# wait for one more message before the service scores; set for this process's publishers too
NO_WAITS = {"MARLGUARD_EXPRESS": "1", "MARLGUARD_IDLE_WAIT_MS": "0"}

CONFIGS = (  # (name, detector flags, environment, one record a message, full lane on)
    ("fast lane alone, multi-frame", ("--lanes", "fast"), {}, False, False),
    ("fast lane alone, 1 record/msg", ("--lanes", "fast"), {}, True, False),
    ("fast lane alone, 1 record/msg, old decode", ("--lanes", "fast"), {"MARLGUARD_DECODE": "per-message"}, True, False),
    ("fast lane alone, multi-frame, no waits", ("--lanes", "fast"), NO_WAITS, False, False),
    ("fast lane alone, 1 record/msg, no waits", ("--lanes", "fast"), NO_WAITS, True, False),
    ("both lanes, full lane a thread, multi-frame", ("--full-lane", "thread"), {}, False, True),
    ("both lanes, full lane a process, multi-frame", ("--full-lane", "process"), {}, False, True),
    ("both lanes, full lane a thread, 1 record/msg", ("--full-lane", "thread"), {}, True, True),
    ("both lanes, full lane a process, 1 record/msg", ("--full-lane", "process"), {}, True, True),
)


def run_lanes_bench(endpoint: str, quick: bool = False, env: str = "spread") -> None:
    rounds = 4 if quick else 16
    print(f"load average at start: {', '.join(f'{v:.1f}' for v in os.getloadavg())}")
    with tempfile.TemporaryDirectory(prefix="marlguard-bench-lanes-") as tmp:
        folder = Path(tmp)
        models = fit_every_model(env, folder, quick)
        records = bench_records(env, 128, rounds, seed=seed_range("demo/bench_live").start)
        warm = bench_records(env, 128, 1, seed=seed_range("demo/bench_warmup").start)
        recordings = folder / "rrd"
        detector = ("detect", "--connect", endpoint, "--env", env, "--models", str(models), "--status-every", "3600",
                    "--rerun-dir", str(recordings))
        results = []
        for name, flags, extra_env, per_message, full in CONFIGS:
            shutil.rmtree(recordings, ignore_errors=True)
            rows, ceiling = _measure(endpoint, env, (*detector, *flags), records, warm, full, per_message, extra_env,
                                     quick)
            results.append((name, rows, ceiling, len(list(recordings.glob("*.rrd")))))
            print(f"  ... {name} done (load average {os.getloadavg()[0]:.1f})", file=sys.stderr)
        catch_up = catch_up_rates(models, folder / f"{env}-lanes-clean.parquet")
    _print(env, results)
    print(f"  load average at end: {', '.join(f'{v:.1f}' for v in os.getloadavg())}")
    print("  full lane catching up, in this process (scoring + encoding, no Zenoh): "
          + ", ".join(f"micro-batches joined up to {rows:,} windows {rate:,.0f} steps/s" for rows, rate in catch_up))


class _NoPublisher:
    """Stands in for a RecordPublisher: the records are encoded, then dropped (no Zenoh)."""

    n_shards = 1

    def publish_bytes(self, episode, kind, payload) -> None:
        pass


def catch_up_rates(models_dir: Path, dataset: Path, n: int = 6400, batch: int = 128) -> list[tuple[int, float]]:
    """[(max_rows, steps/s)] of a full lane handed ``n`` steps at once in micro-batches of ``batch``."""
    from marlguard.detector.live.full_lane import Block, FullLane, lanes_of
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.windows import windows_of
    from marlguard.streams.datasets.dataset import read_dataset

    ms = load_model_set(models_dir)
    w = windows_of(read_dataset(dataset))
    idx = np.arange(n) % len(w.x)
    x, mask, out = w.x[idx], w.mask[idx], []
    for max_rows in (batch, 4096):
        lane = FullLane({k: ms.models[k] for k in lanes_of(ms)[1]}, ms.id, lambda run: _NoPublisher(),
                        max_rows=max_rows)
        t0 = time.perf_counter()
        for k in range(0, n, batch):
            lane.submit(Block(x[k : k + batch], mask[k : k + batch], ["r"] * batch, np.arange(batch),
                              np.full(batch, k // batch), [None] * batch))
        lane.drain(600.0)
        out.append((max_rows, n / (time.perf_counter() - t0)))
        lane.close()
    return out


def _measure(endpoint: str, env: str, detector: tuple, records: list, warm: list, full: bool, per_message: bool,
             extra_env: dict, quick: bool):
    """[(load, verdicts' LiveResult, the full lane's figures or None)], raw Zenoh's messages/s."""
    from marlguard.streams.codec.frame import encode
    from marlguard.streams.records import Step

    step = next(r for r in warm if isinstance(r, Step))
    with _environment(extra_env), child("router", "--listen", endpoint, stdout=sys.stderr) as router, _listening(endpoint, router), \
            child(*detector, stderr=sys.stderr, stop_timeout_s=120.0, env={**os.environ, **extra_env}), \
            session(SessionSettings(connect=[endpoint])) as sess:
        if alive.wait_for_detectors(sess, env, 1, 120.0):
            raise RuntimeError("bench: the detector did not come up")
        ceiling = raw_ceiling(sess, encode(step), 30_000 if quick else 100_000)
        rows = []
        loads = (("warm-up", 0, warm), ("flat out", 0, records), ("paced 5,000/s", 5_000, records),
                 ("paced 20,000/s", 20_000, records))
        for name, load, what in loads:
            sink = ScoresSink(sess, env) if full else None  # the warm-up: torch's and Zenoh's, both lanes
            result = run_live(sess, env, what, load, f"l{load}{len(rows)}", per_message=per_message)
            rows.append((name, result, _full_lane(sink, result) if full else None))
            if sink is not None:
                sink.close()
        rows = rows[1:]
    return rows, ceiling


@contextlib.contextmanager
def _environment(extra: dict):
    """``extra`` in this process's environment for the block (the publishers read MARLGUARD_EXPRESS when declared)."""
    before = {k: os.environ.get(k) for k in extra}
    os.environ.update(extra)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def _listening(endpoint: str, router, timeout_s: float = 30.0):
    """Returns once the router child accepts connections on ``endpoint`` (tcp/HOST:PORT): a port the previous
    configuration's router just released may take a moment to be bound again."""
    import socket

    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection((host, int(port)), timeout=1.0).close()
            break
        except OSError:
            if router.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"bench: the router on {endpoint} did not come up") from None
            time.sleep(0.2)
    yield


def _print(env: str, results: list) -> None:
    n_models = next((rows[0][2][4] for _, rows, _, _ in results if rows[0][2]), 0)
    print(f"detector, two lanes: one `marlguard detect` process (and its `marlguard score-lane` child where the "
          f"full lane is a process), a {env} set of every model (fast lane: primary + sequential base; full lane: "
          f"the {n_models} others), recordings on, {results[0][1][0][1].steps} steps per row, 128 concurrent "
          f"episodes, router on loopback, a fresh router and detector per configuration")
    print(f"  {'load':16s} {'lane':5s} {'steps/s':>10s} {'of steps':>9s} {'p50 ms':>9s} {'p99 ms':>9s}")
    for name, rows, ceiling, n_rrd in results:
        print(f"  {name} ({n_rrd} recordings); raw Zenoh, 1 step/msg, {ceiling:,.0f} messages/s (the ceiling)")
        for load, fast, lane in rows:
            print(f"  {load:16s} {'fast':5s} {fast.steps_per_s:10,.0f} {fast.verdicts / fast.steps:9.0%} "
                  f"{fast.p50_ms:9.1f} {fast.p99_ms:9.1f}")
            if lane is not None:
                n_full, rate, p50, p99, _ = lane
                print(f"  {'':16s} {'full':5s} {rate:10,.0f} {n_full / fast.steps:9.0%} {p50:9.1f} {p99:9.1f}")
