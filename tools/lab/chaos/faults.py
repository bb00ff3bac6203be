"""Which member a fault kills, and what is kept of each fault.

Every ``every_s`` seconds one of {a worker, the router, a generator} is chosen with equal chance from a
seeded rng (then which worker or generator, uniformly), SIGKILLed, and started again ``pause_s`` later.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from marlguard.tools.lab.chaos.cluster import Cluster, Member

KINDS = ("worker", "router", "generator")


@dataclass
class Fault:
    target: str  # "worker 1", "router", "generator 0"
    at_s: float  # seconds into the soak
    killed_ns: int  # wall clock of the kill (the sent logs' clock)
    member: Member = field(repr=False)
    life: int = 0  # the life that was killed
    back_s: float | None = None  # kill to ready again

    def as_dict(self) -> dict:
        return {"target": self.target, "at_s": round(self.at_s, 1), "life_killed": self.life,
                "back_after_s": None if self.back_s is None else round(self.back_s, 1)}


class FaultPlan:
    def __init__(self, cluster: Cluster, every_s: float, pause_s: float, seed: int):
        self.cluster, self.every_s, self.pause_s = cluster, every_s, pause_s
        self.rng = np.random.default_rng(seed)
        self.faults: list[Fault] = []
        self.t0 = time.monotonic()  # the soak's start: faults at t0 + every_s, t0 + 2 every_s, ...
        self._next = self.t0 + every_s
        self._killed_at: dict[int, float] = {}  # fault index -> monotonic kill time

    def due(self, until: float) -> Fault | None:
        """Kills the next member if its time has come (before ``until``, monotonic); the fault, else None."""
        now = time.monotonic()
        if now < self._next or self._next >= until:
            return None
        self._next += self.every_s
        kind = KINDS[int(self.rng.integers(len(KINDS)))]
        pool = {"worker": self.cluster.workers, "router": [self.cluster.router],
                "generator": self.cluster.generators}[kind]
        m = pool[int(self.rng.integers(len(pool)))]
        fault = Fault(m.name, now - self.t0, time.time_ns(), m, m.life)
        self.cluster.kill(m, self.pause_s)
        self._killed_at[len(self.faults)] = now
        self.faults.append(fault)
        return fault

    def note_recoveries(self) -> None:
        """Fills in how long each fault's member took to be ready again."""
        for i, f in enumerate(self.faults):
            m = f.member
            if f.back_s is None and m.life > f.life and m.ready_at is not None:
                f.back_s = m.ready_at - self._killed_at[i]
