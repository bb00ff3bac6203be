"""`marlguard soak`: a steady stream for a set time through router and detector, on loopback only.

It runs a router in this process, `marlguard detect` as a child process and a paced publisher of
synthetic episodes in a thread, then reports: steps sent and judged, steps lost (sent, never judged,
after a drain), duplicate verdicts, detector rejects, step-to-verdict latency percentiles (the step's
send time to its verdict's arrival, one clock), and the detector's resident memory (RSS) after warm-up
and at the end. Bounded in time (``--duration``) and by the rate; exit 1 when anything was lost.

With ``--faults`` (soak_faults.py, tools/lab/chaos) the router, the detector workers and the generators are
child processes, killed at random and started again, and every step sent is accounted for from outside.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np

from marlguard.streams.errors import RuntimeFailure, UsageError
from marlguard.streams.records import Diagnostic, Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.publish import RecordPublisher
from marlguard.streams.transport.session import SessionSettings, router_settings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from marlguard.tools.lab.procs import child
from marlguard.tools.lab.synthetic import synthetic_episode


def add_parser(sub) -> None:
    p = sub.add_parser("soak", help="steady streaming through router + detector for a set time; losses, latency, memory",
                       description=__doc__.split("\n\n")[1])
    p.add_argument("--listen", default="tcp/127.0.0.1:7449", metavar="EP", help="loopback endpoint of the router")
    p.add_argument("--duration", type=float, default=600.0, metavar="S", help="seconds of streaming (default 600)")
    p.add_argument("--rate", type=float, default=500.0, help="steps per second (default 500)")
    p.add_argument("--shards", type=int, default=2)
    p.add_argument("--report-every", type=float, default=30.0, metavar="S")
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON here")
    chaos = p.add_argument_group("faults", "with --faults: the router, the workers and the generators are child "
                                 "processes, one killed (SIGKILL) at random every --fault-every seconds and started "
                                 "again; every step sent is judged, reported with its reason, or lost (exit 1)")
    chaos.add_argument("--faults", action="store_true", help="the chaos soak (default off)")
    chaos.add_argument("--workers", type=int, default=2, help="detector workers, each `detect --worker i/N` (default 2)")
    chaos.add_argument("--generators", type=int, default=1, help="synthetic generator processes (default 1)")
    chaos.add_argument("--fault-every", type=float, default=60.0, metavar="S", help="seconds between faults (default 60)")
    chaos.add_argument("--fault-pause", type=float, default=1.0, metavar="S",
                       help="a killed process starts again after S seconds (default 1)")
    chaos.add_argument("--seed", type=int, default=0, help="seed of the faults' choices (default 0)")
    chaos.add_argument("--hostile", type=float, default=0.0, metavar="R",
                       help="also put R hostile payloads and spoofed steps a second on the step keys (default 0)")
    chaos.add_argument("--logs", metavar="DIR", help="folder of the processes' logs and sent logs (default: a temporary one)")
    p.set_defaults(func=run)


def rss_mb(pid: int) -> float:
    """Resident memory of a process in MiB (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class Pacer(threading.Thread):
    """Publishes synthetic episodes at ``rate`` steps/s until told to stop; notes each step's send time."""

    def __init__(self, pub: RecordPublisher, rate: float, sent: dict):
        super().__init__(daemon=True)
        self.pub, self.period, self.sent = pub, 1.0 / rate, sent
        self.stop = threading.Event()
        self.steps = 0

    def run(self) -> None:
        next_at, e = time.perf_counter(), 0
        while not self.stop.is_set():
            begin, pairs, end = synthetic_episode("spread", "soak", e, seed=e, n_shards=self.pub.n_shards)
            self.pub.publish(begin)
            for step, _ in pairs:
                self.sent[(e, step.t)] = time.time_ns()
                self.pub.publish(step)
                self.steps += 1
                next_at += self.period
                time.sleep(max(0.0, next_at - time.perf_counter()))
            self.pub.publish(end)
            e += 1


def run(args) -> int:
    if not args.listen.startswith("tcp/127.") and not args.listen.startswith("tcp/localhost"):
        raise UsageError("--listen must be a loopback endpoint")
    if args.faults:
        from marlguard.tools.commands.soak_faults import run_faults

        return run_faults(args)
    sent: dict[tuple[int, int], int] = {}
    lat_ms: list[float] = []
    tally = {"verdicts": 0, "duplicates": 0, "rejects": 0}
    detect = ("detect", "--connect", args.listen, "--env", "spread", "--shards", str(args.shards),
              "--status-every", str(args.report_every), "--instance", "soak")
    with session(router_settings(args.listen)), session(SessionSettings(connect=[args.listen])) as sess, \
            child(*detect) as det, RecordPublisher(sess, "spread", "soak", args.shards) as pub, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "verdict"), keys.diag_key("detector", "soak")],
                             "soak", "soak") as sub:
        if not pub.wait_for_subscribers(120.0):
            raise RuntimeFailure("the detector did not subscribe within 120 s")
        pacer = Pacer(pub, args.rate, sent)
        t0 = time.monotonic()
        pacer.start()
        rss = {}
        next_report = t0 + args.report_every
        while time.monotonic() - t0 < args.duration:
            _take(sub, sent, lat_ms, tally)
            now = time.monotonic()
            if "start" not in rss and now - t0 >= min(10.0, args.duration / 4):  # after warm-up
                rss["start"] = rss_mb(det.pid)
            if now >= next_report:
                print(_line(now - t0, pacer.steps, tally, lat_ms, rss_mb(det.pid)), flush=True)
                next_report += args.report_every
        pacer.stop.set()
        pacer.join()
        drain_until = time.monotonic() + 15.0
        while sent and time.monotonic() < drain_until:
            _take(sub, sent, lat_ms, tally)
        rss["end"] = rss_mb(det.pid)
        summary = _summary(args, pacer.steps, tally, lat_ms, rss, len(sent))
    print("soak: " + json.dumps(summary), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
    return 0 if summary["lost"] == 0 and summary["duplicates"] == 0 else 1


def _take(sub, sent, lat_ms, tally) -> None:
    got = sub.get(timeout_s=0.1)
    if got is None:
        return
    rec = got.record
    if isinstance(rec, Diagnostic):
        tally["rejects"] += rec.kind == "reject"
    elif isinstance(rec, Verdict):
        t_sent = sent.pop((rec.episode, rec.t), None)
        if t_sent is None:
            tally["duplicates"] += 1
        else:
            tally["verdicts"] += 1
            lat_ms.append((got.received_ns - t_sent) / 1e6)


def _pct(lat_ms, q) -> float:
    return round(float(np.percentile(lat_ms, q)), 2) if lat_ms else float("nan")


def _line(elapsed, steps, tally, lat_ms, rss) -> str:
    recent = lat_ms[-5000:]
    return (f"soak: {elapsed:5.0f} s | {steps} steps sent | {tally['verdicts']} judged | latency p50 "
            f"{_pct(recent, 50)} ms p99 {_pct(recent, 99)} ms | detector RSS {rss:.0f} MiB")


def _summary(args, steps, tally, lat_ms, rss, lost) -> dict:
    return {"duration_s": args.duration, "rate": args.rate, "steps": steps, "judged": tally["verdicts"],
            "lost": lost, "duplicates": tally["duplicates"], "rejects": tally["rejects"],
            "latency_ms": {f"p{q}": _pct(lat_ms, q) for q in (50, 90, 99, 99.9)} | {"max": _pct(lat_ms, 100)},
            "rss_mib": {k: round(v, 1) for k, v in rss.items()}}
