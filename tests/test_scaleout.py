"""Scale-out: two workers share four shards; one is killed and a replacement with the same --worker takes
over its shards. The generator holds the orphaned shards' records meanwhile, so nothing is silently lost:
every step gets a verdict, or its episode is reported (incomplete, or its steps rejected as never begun)."""

from __future__ import annotations

import subprocess
import time
from collections import defaultdict

import pytest

from marlguard.streams.records import Diagnostic, Verdict
from tests.conftest import marlguard, stop
from tests.test_faults import watch
from tests.test_live import start_detector

EPISODES, STEPS, SHARDS = 80, 25, 4


def _episode_of(message: str, run: str) -> int | None:
    if f"{run}/" not in message:
        return None
    return int(message.split(f"{run}/")[1].split()[0].rstrip(",:"))


def test_a_replacement_worker_takes_over_and_nothing_is_silently_lost(router):
    workers = {i: start_detector(router, "--worker", f"{i}/2", "--shards", str(SHARDS)) for i in range(2)}
    sess, sub = watch(router)
    gen = subprocess.Popen(marlguard("synth", "--connect", router, "--episodes", str(EPISODES), "--steps", str(STEPS),
                                     "--shards", str(SHARDS), "--rate", "400", "--run", "takeover",
                                     "--hold-detectors", "60"), stderr=subprocess.PIPE, text=True)
    records = []
    try:
        _read(sub, records, 1.5)
        workers[0].kill()  # no goodbye: its token vanishes with the process
        workers[0].wait()
        killed_at = len(records)
        _read(sub, records, 1.0)
        workers[0] = start_detector(router, "--worker", "0/2", "--shards", str(SHARDS))
        gen.wait(timeout=120)
        _read(sub, records, 2.0)
    finally:
        for w in workers.values():
            stop(w)
        sub.close()
        sess.__exit__(None, None, None)
    log = gen.stderr.read()
    assert gen.returncode == 0, log
    assert "holding" in log and "went out while" not in log, log  # held, and nothing sent into the void
    judged = defaultdict(set)
    for r in records:
        if isinstance(r, Verdict):
            judged[r.episode].add(r.t)
    reported = {_episode_of(r.message, "takeover") for r in records if isinstance(r, Diagnostic)}
    for line in log.splitlines():  # the generator names episodes in flight when their detector died
        if "in flight" in line:
            reported |= {int(e) for e in line.split("episodes ")[1].split(" in flight")[0].split(", ")}
    after = {r.episode % SHARDS for r in records[killed_at:] if isinstance(r, Verdict)}
    assert {0, 2} <= after, "the replacement did not take over shards 0 and 2"
    silent = [e for e in range(EPISODES) if len(judged[e]) < STEPS and e not in reported]
    assert not silent, f"episodes with missing verdicts and no report: {silent}"
    assert sum(len(ts) for ts in judged.values()) >= EPISODES * STEPS * 0.9


def _read(sub, records, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        got = sub.get(timeout_s=0.1)
        if got is not None:
            records.append(got.record)


@pytest.mark.slow
def test_soak_briefly_loses_nothing_and_memory_stays_flat(tmp_path):
    from tests.conftest import free_port

    out = tmp_path / "soak.json"
    res = subprocess.run(marlguard("soak", "--listen", f"tcp/127.0.0.1:{free_port()}", "--duration", "40",
                                   "--rate", "400", "--report-every", "10", "--json", str(out)),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    import json

    s = json.loads(out.read_text())
    assert s["lost"] == 0 and s["duplicates"] == 0 and s["judged"] == s["steps"] >= 40 * 400 * 0.9
    assert s["rss_mib"]["end"] - s["rss_mib"]["start"] < 50
    assert s["latency_ms"]["p50"] < 100
