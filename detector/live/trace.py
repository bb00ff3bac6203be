"""Where a verdict's latency goes: per-step timestamps through the live service, for the latency benchmark.

Off unless the environment names a file (``MARLGUARD_TRACE=path``); then, for every scored step, the service
notes (all ``time.time_ns()``): the send stamp of its message (the publisher's attachment), when the
subscriber's Zenoh callback queued it, when the loop took it (``get_batch`` returned, decode done), when its
micro-batch's scoring began and ended, and when the last verdict of that micro-batch was put. :meth:`close`
writes them as one ``.npz`` (arrays ``run`` (str), ``episode``, ``t``, ``sent``, ``received``, ``taken``,
``scoring``, ``scored``, ``published``, ``batch``); tools/lab/bench/latency.py joins them with the benchmark's
own send and receive times. Costs a few list appends per step when on, one attribute test when off.
"""

from __future__ import annotations

import os
import time

import numpy as np

FIELDS = ("sent", "received", "taken", "scoring", "scored", "published", "batch")


class LatencyTrace:
    def __init__(self, path: str):
        self.path = path
        self.keys: list[tuple[str, int, int]] = []
        self.rows: list[tuple[int, ...]] = []
        self._taken: dict[int, tuple[int, int]] = {}  # id(Received.record) -> (queued, taken by the loop)

    def took(self, got: list) -> None:
        now = time.time_ns()
        for one in got:
            self._taken[id(one.record)] = (one.received_ns, now)

    def scored(self, batch: list, scoring: int, scored: int) -> None:
        published = time.time_ns()
        for _ep, rec, _gap, sent in batch:
            self.keys.append((rec.run, rec.episode, rec.t))
            self.rows.append((sent or 0, *self._taken.pop(id(rec), (0, 0)), scoring, scored, published, len(batch)))

    def close(self) -> None:
        if not self.rows:
            return
        rows = np.asarray(self.rows, np.int64)
        np.savez(self.path, run=np.asarray([k[0] for k in self.keys]), episode=np.asarray([k[1] for k in self.keys]),
                 t=np.asarray([k[2] for k in self.keys]), **{f: rows[:, i] for i, f in enumerate(FIELDS)})


def trace_from_env() -> LatencyTrace | None:
    path = os.environ.get("MARLGUARD_TRACE")
    return LatencyTrace(path) if path else None
