"""A chaos soak: the cluster streams for ``duration_s`` while the fault plan kills a member at random every
``fault_every_s``; afterwards every sent step is accounted for (ledger.py) and the summary returned.

With ``hostile_rate``, the soak's own session puts hostile payloads and spoofed steps on the way (hostile.py).
Order: the router; the soak's own subscriber (verdicts and diagnostics, on the router); the workers; the
generators. At the end: every killed member back and ready; the generators stopped (Ctrl-C: they drain);
the verdicts in flight taken until ``drain_s`` passes or nothing comes for ``quiet_s``; the workers stopped
(Ctrl-C: each reports its open episodes incomplete) and their reports taken; the router stopped.
"""

from __future__ import annotations

import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from marlguard.streams.errors import RuntimeFailure
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from marlguard.tools.lab.chaos.cluster import Cluster
from marlguard.tools.lab.chaos.faults import FaultPlan
from marlguard.tools.lab.chaos.hostile import Injector
from marlguard.tools.lab.chaos.ledger import Ledger
from marlguard.tools.lab.chaos.sent_log import read_sent


@dataclass
class ChaosConfig:
    listen: str = "tcp/127.0.0.1:7449"  # the router child's endpoint (loopback)
    env: str = "spread"
    duration_s: float = 600.0  # streaming time, faults included
    rate: float = 500.0  # steps per second over all generators (each rate / generators)
    workers: int = 2  # detector workers, `marlguard detect --worker i/N`
    generators: int = 1  # synthetic publishers, each `marlguard synth --sent-log`
    shards: int = 2  # shard count S (workers split them: keys.shards_of_worker)
    fault_every_s: float = 60.0  # one member killed this often
    pause_s: float = 1.0  # a killed member starts again after this
    seed: int = 0  # the fault plan's rng
    lanes: str = "fast"  # the workers' lanes
    hold_s: float = 120.0  # a generator holds records this long while their shard has no live detector
    status_every_s: float = 10.0  # the workers' status lines (in their logs)
    report_every_s: float = 30.0  # the soak's own progress lines
    drain_s: float = 180.0  # the most time after the generators stop to take the verdicts of lagging workers
    quiet_s: float = 3.0  # ... or until nothing arrived for this long
    hostile_rate: float = 0.0  # hostile payloads and spoofed steps a second, put by the soak (hostile.py)
    start_timeout_s: float = 180.0  # the most time for the first start of every member
    logs: str | None = None  # folder of the members' logs and sent logs (default: a temporary one)


def run_chaos(cfg: ChaosConfig, say=print) -> dict:
    logs = Path(cfg.logs or tempfile.mkdtemp(prefix="marlguard-chaos-"))
    logs.mkdir(parents=True, exist_ok=True)
    cluster, ledger = Cluster(cfg, logs), Ledger()
    try:
        cluster.start(cluster.router)
        _must_start(cluster, [cluster.router], cfg.start_timeout_s)
        with session(SessionSettings(connect=[cfg.listen])) as sess, \
                RecordSubscriber(sess, [keys.env_keyexpr(cfg.env, "verdict"), keys.DIAG_ALL], "soak", "chaos") as sub:
            for m in cluster.workers:
                cluster.start(m)
            _must_start(cluster, cluster.workers, cfg.start_timeout_s)
            for m in cluster.generators:
                cluster.start(m)
            _must_start(cluster, cluster.generators, cfg.start_timeout_s)
            injector = Injector(sess, cfg.env, cfg.shards, cfg.hostile_rate, ledger, cfg.seed)
            plan = _stream(cfg, cluster, sub, ledger, say, injector)
            _finish(cfg, cluster, sub, ledger, say)
            plan.note_recoveries()
    finally:
        cluster.kill_all()
    return _summary(cfg, cluster, plan, ledger, logs) | {"injected": dict(injector.injected)}


def _must_start(cluster: Cluster, members, timeout_s: float) -> None:
    late = cluster.wait_ready(members, timeout_s)
    if late:
        names = ", ".join(f"{m.name} (log {cluster.log_of(m)})" for m in late)
        raise RuntimeFailure(f"chaos soak: not ready after {timeout_s:g} s: {names}")


def _take(sub, ledger: Ledger, timeout_s: float) -> int:
    got = sub.get_batch(timeout_s=timeout_s)
    for one in got:
        ledger.take(one.record)
    return len(got)


def _stream(cfg: ChaosConfig, cluster: Cluster, sub, ledger: Ledger, say, injector: Injector) -> FaultPlan:
    plan = FaultPlan(cluster, cfg.fault_every_s, cfg.pause_s, cfg.seed)
    t0 = plan.t0
    next_report = t0 + cfg.report_every_s
    while (now := time.monotonic()) - t0 < cfg.duration_s:
        _take(sub, ledger, 0.05)
        injector.tick()
        fault = plan.due(t0 + cfg.duration_s)
        if fault is not None:
            say(f"chaos: {now - t0:5.0f} s | fault {len(plan.faults)}: {fault.target} SIGKILLed")
        for line in cluster.poll():
            say(f"chaos: {now - t0:5.0f} s | {line}")
        plan.note_recoveries()
        if now >= next_report:
            say(f"chaos: {now - t0:5.0f} s | {ledger.judged} judged | {len(plan.faults)} faults | diagnostics "
                + (", ".join(f"{k} {v}" for k, v in sorted(ledger.diagnostics.items())) or "none"))
            next_report += cfg.report_every_s
    return plan


def _finish(cfg: ChaosConfig, cluster: Cluster, sub, ledger: Ledger, say) -> None:
    deadline = time.monotonic() + cfg.start_timeout_s
    while cluster.pending() and time.monotonic() < deadline:  # every killed member back before the end
        _take(sub, ledger, 0.05)
        for line in cluster.poll():
            say(f"chaos: end | {line}")
    cluster.stop(cluster.generators)
    _drain(sub, ledger, cfg.drain_s, cfg.quiet_s)
    cluster.stop(cluster.workers)
    _drain(sub, ledger, cfg.quiet_s * 2, cfg.quiet_s)


def _drain(sub, ledger: Ledger, most_s: float, quiet_s: float) -> None:
    end = time.monotonic() + most_s
    last = time.monotonic()
    while time.monotonic() < end and time.monotonic() - last < quiet_s:
        if _take(sub, ledger, 0.1):
            last = time.monotonic()


_RECOVERED = re.compile(r"(\d+) recovered|recovered[ =:]+(\d+)")


def recovered_count(logs: list[Path]) -> int | None:
    """Steps the workers say they recovered (zenoh.ext recovery, where a detector reports ``recovered``): the
    last figure in each worker life's log, summed; None when no log names the field."""
    total, named = 0, False
    for path in logs:
        hits = _RECOVERED.findall(path.read_text(errors="replace")) if path.exists() else []
        if hits:
            named = True
            total += int(hits[-1][0] or hits[-1][1])
    return total if named else None


def _summary(cfg: ChaosConfig, cluster: Cluster, plan: FaultPlan, ledger: Ledger, logs: Path) -> dict:
    sents = [read_sent(cluster.sent_log_of(m), m.run) for m in cluster.lives]
    counts = ledger.account(sents, [f.killed_ns for f in plan.faults])
    total = counts["total"]
    sent = sum(s.n_steps for s in sents)
    worker_logs = [logs / f"worker{m.index}-{life}.log" for m in cluster.workers for life in range(m.life + 1)]
    faults = [f.as_dict() | {"steps": counts["per_interval"][i + 1]} for i, f in enumerate(plan.faults)]
    return {"asked_rate": cfg.rate, "sustained_rate": round(sent / cfg.duration_s, 1), "duration_s": cfg.duration_s,
            "workers": cfg.workers, "generators": cfg.generators, "shards": cfg.shards, "seed": cfg.seed,
            "fault_every_s": cfg.fault_every_s, "sent": sent, "judged": total.get("judged", 0),
            "reported": {k.split(":", 1)[1]: v for k, v in sorted(total.items()) if k.startswith("reported:")},
            "lost": total.get("lost", 0), "lost_examples": counts["lost_examples"],
            "duplicates": ledger.duplicates, "judged_unlogged": counts["judged_unlogged"],
            "recovered": recovered_count(worker_logs),
            "recovered_at_close": ledger.recovered_at_close, "diagnostics": dict(sorted(ledger.diagnostics.items())),
            "before_faults": counts["per_interval"][0], "faults": faults,
            "exited_by_themselves": {m.name: m.exits for m in cluster.members if m.exits}, "logs": str(logs)}
