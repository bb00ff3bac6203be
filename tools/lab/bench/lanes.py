"""Two-lane detector benchmark: one `marlguard detect` process with a set of every registered model, its
verdicts (the fast lane) and its full lane's scores records timed at once, beside raw Zenoh in the same run.

The set is fitted here on a small dataset (clean + randomly-timed 50 % episodes of the shipped team, one
epoch for the networks): speed does not depend on how long a model trained. Its fast lane is the set's
primary and its sequential statistic's model (chosen by rank, as a shipped set's), the full lane every
other model. This process publishes the same step-major episodes as the detector benchmark and records when
each verdict and each scores row arrives: latency = arrival here - step sent from here. A full-lane row
counts once its step's scores record arrived; "of steps" says whether any was lost. The same loads through
the same detector with ``--lanes fast`` (the full lane off) come first, as the baseline of the fast lane.
Last, in this process and without Zenoh, how fast a lagging full lane catches up: 6,400 steps queued as
micro-batches of 128, scored as they are and joined up to 4,096 windows a call (full_lane.py).
"""

from __future__ import annotations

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


def run_lanes_bench(endpoint: str, quick: bool = False, env: str = "spread") -> None:
    rounds = 4 if quick else 16
    with tempfile.TemporaryDirectory(prefix="marlguard-bench-lanes-") as tmp:
        folder = Path(tmp)
        models = fit_every_model(env, folder, quick)
        records = bench_records(env, 128, rounds, seed=seed_range("demo/bench_live").start)
        warm = bench_records(env, 128, 1, seed=seed_range("demo/bench_warmup").start)
        recordings = folder / "rrd"
        detector = ("detect", "--connect", endpoint, "--env", env, "--models", str(models), "--status-every", "3600",
                    "--rerun-dir", str(recordings))
        alone, _ = _measure(endpoint, env, (*detector, "--lanes", "fast"), records, warm, full=False)
        shutil.rmtree(recordings, ignore_errors=True)
        rows, ceiling = _measure(endpoint, env, detector, records, warm)
        n_rrd = len(list(recordings.glob("*.rrd")))
        catch_up = catch_up_rates(models, folder / f"{env}-lanes-clean.parquet")
    _print(env, alone, rows, ceiling, n_rrd)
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


def _measure(endpoint: str, env: str, detector: tuple, records: list, warm: list, full: bool = True):
    """[(load, verdicts' LiveResult, the full lane's figures or None)], raw Zenoh's messages/s."""
    from marlguard.streams.codec.frame import encode
    from marlguard.streams.records import Step

    step = next(r for r in warm if isinstance(r, Step))
    with child("router", "--listen", endpoint, stdout=sys.stderr), \
            child(*detector, stderr=sys.stderr, stop_timeout_s=60.0), \
            session(SessionSettings(connect=[endpoint])) as sess:
        if alive.wait_for_detectors(sess, env, 1, 120.0):
            raise RuntimeError("bench: the detector did not come up")
        ceiling = raw_ceiling(sess, encode(step), 100_000)
        rows = []
        for name, load, what in (("warm-up", 0, warm), ("flat out", 0, records), ("paced 5,000/s", 5_000, records)):
            sink = ScoresSink(sess, env) if full else None  # the warm-up: torch's and Zenoh's, both lanes
            result = run_live(sess, env, what, load, f"l{load}{len(rows)}")
            rows.append((name, result, _full_lane(sink, result) if full else None))
            if sink is not None:
                sink.close()
        rows = rows[1:]
    return rows, ceiling


def _print(env: str, alone: list, rows: list, ceiling: float, n_rrd: int) -> None:
    n_models = rows[0][2][4] if rows else 0
    print(f"detector, two lanes: one `marlguard detect` process, a {env} set of every model (fast lane: primary + "
          f"sequential base; full lane: the {n_models} others), recordings on ({n_rrd} written), "
          f"{rows[0][1].steps} steps per row, router on loopback")
    print(f"  {'load':16s} {'lane':5s} {'steps/s':>10s} {'of steps':>9s} {'p50 ms':>9s} {'p99 ms':>9s}")
    print(f"  {'raw Zenoh, 1 step/msg':22s} {ceiling:10,.0f}   (the ceiling: messages/s, this process to itself)")
    for name, fast, _ in alone:
        print(f"  {name:16s} {'fast':5s} {fast.steps_per_s:10,.0f} {fast.verdicts / fast.steps:9.0%} "
              f"{fast.p50_ms:9.1f} {fast.p99_ms:9.1f}  (--lanes fast: the full lane off)")
    for name, fast, (n_full, rate, p50, p99, _) in rows:
        print(f"  {name:16s} {'fast':5s} {fast.steps_per_s:10,.0f} {fast.verdicts / fast.steps:9.0%} "
              f"{fast.p50_ms:9.1f} {fast.p99_ms:9.1f}")
        print(f"  {'':16s} {'full':5s} {rate:10,.0f} {n_full / fast.steps:9.0%} {p50:9.1f} {p99:9.1f}")
