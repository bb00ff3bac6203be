"""Where the fast lane's publish -> verdict latency goes: one `marlguard detect --lanes fast` process (shipped
set, recordings on) traced step by step (detector/live/trace.py), beside this process's own send and receive
times, for each variant of the service in this one run (a fresh router and detector each).

Stages of one step (medians and p99 over every step of a load, ms):
  encode   bench stamp -> the step's message put (the bench stamps a round before encoding it)
  zenoh    put -> the detector's Zenoh callback queued it (router hop, Zenoh batching, the callback's wakeup)
  queue    queued -> the loop took it (its wakeup and decode)
  batch    taken -> its micro-batch's scoring began (waiting for the micro-batch to close)
  score    scoring (windows, fast-lane models, alarms)
  verdict  scored -> the micro-batch's last verdict put (encode + put, recordings' publisher)
  back     put -> this process's verdict callback (router hop back, Zenoh batching, the callback's wakeup)

Run: ``marlguard bench --only latency [--rounds 4] [--variants old,express,...] [--loads mf5000,...] [--repeat 3]``
(each variant in turn, the cycle repeated: on a shared machine compare variants within one cycle).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from marlguard.streams.seeds import seed_range
from marlguard.streams.transport import alive
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.tools.lab.bench.detector import bench_records, run_live
from marlguard.tools.lab.bench.lanes import _listening
from marlguard.tools.lab.procs import child

VARIANTS = {  # name -> the detector's environment (and this process's publishers', for express)
    "old": {"MARLGUARD_EXPRESS": "0", "MARLGUARD_IDLE_WAIT_MS": "0.3"},
    "express": {"MARLGUARD_EXPRESS": "1", "MARLGUARD_IDLE_WAIT_MS": "0.3"},
    "no-idle-wait": {"MARLGUARD_EXPRESS": "0", "MARLGUARD_IDLE_WAIT_MS": "0"},
    "new": {"MARLGUARD_EXPRESS": "1", "MARLGUARD_IDLE_WAIT_MS": "0"},
    "new+switch": {"MARLGUARD_EXPRESS": "1", "MARLGUARD_IDLE_WAIT_MS": "0", "MARLGUARD_SWITCH_INTERVAL_MS": "0.5"},
}
STAGES = ("encode", "zenoh", "queue", "batch", "score", "verdict", "back", "total")
LOADS = "mf1000,mf5000,rm5000,mf20000"  # mf: the generator's multi-frame messages, rm: one record a message; steps/s


def parse_loads(text: str) -> list[tuple[str, int, bool]]:
    """[(name, steps/s, one record a message)] of e.g. "mf5000,rm5000"."""
    out = []
    for item in text.split(","):
        per_message, rate = item[:2] == "rm", int(item[2:])
        out.append((f"{'1 record/msg' if per_message else 'multi-frame'} {rate:,}/s", rate, per_message))
    return out


def stages(trace: dict, result) -> dict[str, np.ndarray]:
    """Per-stage ms of every traced step of ``result`` that got its verdict here."""
    keys = list(zip(trace["run"].tolist(), trace["episode"].tolist(), trace["t"].tolist(), strict=True))
    rows = [i for i, k in enumerate(keys) if k in result.sent and k in result.received]
    pick = np.asarray(rows, np.int64)
    bench_sent = np.array([result.sent[keys[i]] for i in rows], np.int64)
    bench_got = np.array([result.received[keys[i]] for i in rows], np.int64)
    col = {f: trace[f][pick] for f in ("sent", "received", "taken", "scoring", "scored", "published")}
    marks = [bench_sent, col["sent"], col["received"], col["taken"], col["scoring"], col["scored"], col["published"],
             bench_got]
    out = {name: (b - a) / 1e6 for name, a, b in zip(STAGES, marks, marks[1:], strict=False)}
    out["total"] = (bench_got - bench_sent) / 1e6
    out["batch size"] = trace["batch"][pick].astype(float)
    return out


def measure(endpoint: str, env: str, records: list, warm: list, extra: dict, folder: Path, loads: list) -> list:
    trace_file = folder / "trace.npz"
    trace_file.unlink(missing_ok=True)
    detector = ("detect", "--connect", endpoint, "--env", env, "--status-every", "3600", "--lanes", "fast",
                "--rerun-dir", str(folder / "rrd"))
    own = {k: os.environ.get(k) for k in extra}
    os.environ.update(extra)  # this process's publishers too (express)
    results = []
    try:
        with child("router", "--listen", endpoint, stdout=sys.stderr) as router, _listening(endpoint, router), \
                child(*detector, stderr=sys.stderr, stop_timeout_s=60.0,
                      env={**os.environ, "MARLGUARD_TRACE": str(trace_file)}), \
                session(SessionSettings(connect=[endpoint])) as sess:
            if alive.wait_for_detectors(sess, env, 1, 120.0):
                raise RuntimeError("latency bench: the detector did not come up")
            run_live(sess, env, warm, 0, "w")
            for k, (name, load, per_message) in enumerate(loads):
                results.append((name, run_live(sess, env, records, load, f"v{k}", per_message=per_message)))
    finally:
        for k, v in own.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    trace = dict(np.load(trace_file))
    return [(name, r, stages(trace, r)) for name, r in results]


def run_latency_bench(endpoint: str, rounds: int = 4, variants: str = ",".join(VARIANTS), loads: str = LOADS,
                      repeat: int = 1, env: str = "spread") -> None:
    """Each variant of ``variants`` in turn (the cycle ``repeat`` times), each through ``loads``."""
    records = bench_records(env, 128, rounds, seed=seed_range("demo/bench_live").start)
    warm = bench_records(env, 128, 1, seed=seed_range("demo/bench_warmup").start)
    print(f"load average at start: {', '.join(f'{v:.1f}' for v in os.getloadavg())}")
    with tempfile.TemporaryDirectory(prefix="marlguard-bench-latency-") as tmp:
        for variant in variants.split(",") * repeat:
            rows = measure(endpoint, env, records, warm, VARIANTS[variant], Path(tmp), parse_loads(loads))
            _print(variant, VARIANTS[variant], rows)
    print(f"load average at end: {', '.join(f'{v:.1f}' for v in os.getloadavg())}")


def _print(variant: str, extra: dict, rows: list) -> None:
    print(f"{variant} ({' '.join(f'{k}={v}' for k, v in extra.items())})")
    print(f"  {'load':22s} {'steps':>6s} {'p50/p99 ms:':>12s} " + " ".join(f"{s:>11s}" for s in STAGES)
          + f" {'batch':>9s}")
    for name, r, st in rows:
        cells = " ".join(f"{np.percentile(st[s], 50):5.1f}/{np.percentile(st[s], 99):5.1f}" for s in STAGES)
        b = st["batch size"]
        print(f"  {name:22s} {r.verdicts:6d} {'':12s} {cells} {np.percentile(b, 50):4.0f}/{b.max():4.0f}")
    sys.stdout.flush()
