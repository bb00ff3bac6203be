"""The chaos soak's processes: one `marlguard router`, detector workers and generators, each a child process
that can be SIGKILLed and started again; every one writes its output to a log file of its own.

A member is *ready* once its log says so: the router's "listening" line, a worker's "ready" line, a
generator's first begin in its sent log. A restarted generator is a new run (``chaos-g<i>-<life>``) with a
sent log of its own: a generator that comes back after a kill starts new episodes, it does not resume.
"""

from __future__ import annotations

import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from marlguard.tools.lab.procs import marlguard_cmd

READY_MARK = {"router": "listening", "worker": "ready", "generator": "b "}
RUN_PREFIX = "chaos-g"


@dataclass
class Member:
    kind: str  # "router" | "worker" | "generator"
    index: int
    life: int = -1
    proc: subprocess.Popen | None = None
    started_at: float = 0.0
    ready_at: float | None = None
    restart_at: float | None = None  # when a killed member is due to start again
    exits: list[int] = field(default_factory=list)  # exit codes of lives that ended by themselves

    @property
    def name(self) -> str:
        return "router" if self.kind == "router" else f"{self.kind} {self.index}"

    @property
    def run(self) -> str:
        return f"{RUN_PREFIX}{self.index}-{self.life}"


class Cluster:
    """Starts, kills and restarts the members; ``argv_of(member)`` is the command line of each life."""

    def __init__(self, cfg, logs: Path):
        self.cfg, self.logs = cfg, logs
        self.router = Member("router", 0)
        self.workers = [Member("worker", i) for i in range(cfg.workers)]
        self.generators = [Member("generator", i) for i in range(cfg.generators)]
        self.lives: list[Member] = []  # a copy of every generator life: its run and sent log, for the ledger

    @property
    def members(self) -> list[Member]:
        return [self.router, *self.workers, *self.generators]

    def log_of(self, m: Member) -> Path:
        return self.logs / f"{m.kind}{m.index}-{m.life}.log"

    def sent_log_of(self, m: Member) -> Path:
        return self.logs / f"{m.kind}{m.index}-{m.life}.sent"

    def argv_of(self, m: Member) -> list[str]:
        c = self.cfg
        if m.kind == "router":
            return ["router", "--listen", c.listen]
        if m.kind == "worker":
            return ["detect", "--connect", c.listen, "--env", c.env, "--shards", str(c.shards), "--worker",
                    f"{m.index}/{c.workers}", "--instance", f"chaos-w{m.index}", "--lanes", c.lanes,
                    "--status-every", str(c.status_every_s)]
        return ["synth", "--connect", c.listen, "--env", c.env, "--shards", str(c.shards), "--run", m.run,
                "--episodes", str(10**9), "--rate", str(c.rate / c.generators), "--seed", str(1000 * m.index + m.life),
                "--wait", "60", "--hold-detectors", str(c.hold_s), "--sent-log", str(self.sent_log_of(m))]

    def start(self, m: Member) -> None:
        m.life += 1
        with open(self.log_of(m), "w") as out:
            m.proc = subprocess.Popen(marlguard_cmd(*self.argv_of(m)), stdout=out, stderr=subprocess.STDOUT)
        m.started_at, m.ready_at, m.restart_at = time.monotonic(), None, None
        if m.kind == "generator":
            self.lives.append(Member(m.kind, m.index, m.life))

    def is_ready(self, m: Member) -> bool:
        """Whether ``m`` is up (its mark is in its log); notes when it first was."""
        if m.ready_at is None and m.proc is not None and m.proc.poll() is None:
            path = self.sent_log_of(m) if m.kind == "generator" else self.log_of(m)
            if path.exists() and READY_MARK[m.kind] in path.read_text(errors="replace")[:20000]:
                m.ready_at = time.monotonic()
        return m.ready_at is not None

    def wait_ready(self, members: list[Member], timeout_s: float) -> list[Member]:
        """Waits until every one of ``members`` is ready; returns those that are not after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not all(self.is_ready(m) for m in members):
            time.sleep(0.1)
        return [m for m in members if not self.is_ready(m)]

    def kill(self, m: Member, pause_s: float) -> None:
        """SIGKILL now; due to start again after ``pause_s``."""
        if m.proc is not None and m.proc.poll() is None:
            m.proc.kill()
            m.proc.wait()
        m.restart_at = time.monotonic() + pause_s

    def poll(self) -> list[str]:
        """Starts the members that are due; restarts one that exited by itself (noted); notes who is ready.
        What happened, in words."""
        said, now = [], time.monotonic()
        for m in self.members:
            if m.restart_at is not None and now >= m.restart_at:
                self.start(m)
                said.append(f"{m.name} started again (life {m.life})")
            elif m.restart_at is None and m.proc is not None and m.proc.poll() is not None:
                m.exits.append(m.proc.returncode)
                said.append(f"{m.name} exited by itself with code {m.proc.returncode}; starting it again")
                self.start(m)
            elif m.ready_at is None and self.is_ready(m):
                said.append(f"{m.name} ready (life {m.life}) after {m.ready_at - m.started_at:.1f} s")
        return said

    def pending(self) -> bool:
        """Whether a killed member has yet to start again, or a started one to be ready."""
        return any(m.restart_at is not None or not self.is_ready(m) for m in self.members)

    def stop(self, members: list[Member], timeout_s: float = 15.0) -> None:
        """Ctrl-C (a generator drains, a detector reports its open episodes), then SIGKILL if it hangs."""
        for m in members:
            m.restart_at = None
            if m.proc is not None and m.proc.poll() is None:
                m.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        for m in members:
            if m.proc is None:
                continue
            try:
                m.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                m.proc.kill()
                m.proc.wait()

    def kill_all(self) -> None:
        for m in self.members:
            m.restart_at = None
            if m.proc is not None and m.proc.poll() is None:
                m.proc.kill()
                m.proc.wait()
