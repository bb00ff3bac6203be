"""The chaos soak's outside account (tools/lab/chaos): sent logs read back, every step put in one class,
and (slow) a short `marlguard soak --faults` with real processes killed and started again."""

from __future__ import annotations

import json
import subprocess

import pytest

from marlguard.streams.records import Diagnostic, Verdict
from marlguard.tools.lab.chaos.ledger import LEAD_S, Ledger
from marlguard.tools.lab.chaos.run import recovered_count
from marlguard.tools.lab.chaos.sent_log import SentLog, read_sent
from tests.conftest import free_port, marlguard

RUN = "chaos-g0-0"


def _verdict(e, t, gap=0, run=RUN):
    return Verdict(run, e, t, {"m": 0.5}, False, "set", gap)


def _reject(reason, message):
    return Diagnostic("detector", "w0", "reject", reason, "marlguard/v1/spread/0/x/step", message)


def _sent(tmp_path, lines):
    path = tmp_path / "g.sent"
    log = SentLog(path)
    for tag, *values in lines:
        log.write(tag, *values)
    log.close()
    with open(path, "a") as f:
        f.write("s 9")  # a line torn by a kill: skipped
    return read_sent(path, RUN)


def test_a_sent_log_reads_back_what_was_written(tmp_path):
    sent = _sent(tmp_path, [("b", 0, 10), ("s", 0, 0), ("u", 0, 1), ("e", 0), ("b", 1, 20), ("s", 1, 0), ("f", 1)])
    assert sent.steps == {0: {0, 1}, 1: {0}} and sent.begun_ns == {0: 10, 1: 20}
    assert sent.ended == {0} and sent.uncovered == {(0, 1)} and sent.in_flight == {1: 1} and sent.n_steps == 3


def test_every_sent_step_is_judged_reported_with_its_reason_or_lost(tmp_path):
    lines = [("b", e, 0) for e in range(7)] + [("s", e, t) for e in range(7) for t in range(3)]
    lines = lines[:7 + 5 * 3 + 2] + [("f", 5)] + lines[7 + 5 * 3 + 2:]  # after steps 0, 1 of episode 5
    lines += [("u", 4, 0)]
    sent = _sent(tmp_path, lines)
    ledger = Ledger()
    for rec in [_verdict(0, 0), _verdict(0, 1), _verdict(0, 2), _verdict(0, 2),  # episode 0 judged, one twice
                _verdict(1, 0), _verdict(1, 2, gap=1),  # step 1 missing, the gap says so
                _reject("no_begin", f"step 1 of {RUN}/2, which never began"),
                _reject("incomplete", f"episode {RUN}/3 ended with 3 of 25 steps missing"),
                _reject("oversize", "payload of 9999999 bytes"),  # names nothing: counted only
                _verdict(9, 0, run="someone-else")]:
        ledger.take(rec)
    classes = {(e, t): ledger.classify(sent, e, t) for e in range(7) for t in range(3)}
    assert {classes[0, t] for t in range(3)} == {"judged"} and ledger.duplicates == 1
    assert classes[1, 1] == "reported:gap" and classes[1, 0] == classes[1, 2] == "judged"
    assert classes[2, 1] == "reported:no_begin" and classes[2, 0] == classes[2, 2] == "lost"
    assert {classes[3, t] for t in range(3)} == {"reported:incomplete"}
    assert classes[4, 0] == "reported:uncovered" and classes[4, 1] == "lost"
    assert classes[5, 0] == classes[5, 1] == "reported:in_flight" and classes[5, 2] == "lost"  # sent after the note
    assert {classes[6, t] for t in range(3)} == {"lost"}
    counts = ledger.account([sent], [])
    assert counts["total"]["lost"] == sum(c == "lost" for c in classes.values()) == 8
    assert counts["judged_unlogged"] == 1 and ledger.diagnostics["oversize"] == 1


def test_an_unconfirmed_episode_is_reported_where_no_verdict_came(tmp_path):
    """A replacement worker's ``unconfirmed`` diagnostic names an episode it left to the worker it replaced
    (detector/live/recovery.py): its steps without a verdict are reported, those with one stay judged."""
    sent = _sent(tmp_path, [("b", 0, 0), ("s", 0, 0), ("s", 0, 1), ("b", 1, 0), ("s", 1, 0)])
    ledger = Ledger()
    ledger.take(_verdict(0, 0))
    ledger.take(Diagnostic("detector", "w1", "unconfirmed", "before_join", "marlguard/v1/spread/0/x/end",
                           f"episode {RUN}/0 began and ended before this detector joined: ..."))
    assert [ledger.classify(sent, 0, t) for t in (0, 1)] == ["judged", "reported:before_join"]
    assert ledger.classify(sent, 1, 0) == "lost"


def test_steps_are_counted_in_the_interval_of_the_fault_their_episode_began_near(tmp_path):
    ns = int(1e9)
    sent = _sent(tmp_path, [("b", 0, 1 * ns), ("s", 0, 0), ("b", 1, 9 * ns), ("s", 1, 0), ("b", 2, 30 * ns),
                            ("s", 2, 0)])
    per = Ledger().account([sent], [int((9 + LEAD_S - 0.5) * ns), 31 * ns])["per_interval"]
    assert per == [{"lost": 1}, {"lost": 1}, {"lost": 1}]


def test_recovered_is_read_by_name_and_absent_when_no_worker_names_it(tmp_path):
    a, b = tmp_path / "w0.log", tmp_path / "w1.log"
    a.write_text("detect: 10 steps | 2 recovered\ndetect: 30 steps | 5 recovered\n")
    b.write_text("detect: 7 steps\n")
    assert recovered_count([a, b]) == 5 and recovered_count([b, tmp_path / "none.log"]) is None


@pytest.mark.slow
def test_a_short_chaos_soak_loses_nothing_while_processes_are_killed_and_hostile_payloads_change_nothing(tmp_path):
    out = tmp_path / "chaos.json"
    res = subprocess.run(marlguard("soak", "--faults", "--listen", f"tcp/127.0.0.1:{free_port()}", "--duration", "20",
                                   "--rate", "500", "--fault-every", "5", "--fault-pause", "0.5", "--workers", "2",
                                   "--seed", "3", "--report-every", "10", "--hostile", "20", "--logs", str(tmp_path / "logs"),
                                   "--json", str(out)), capture_output=True, text=True, timeout=300)
    s = json.loads(out.read_text())
    assert res.returncode == 0, res.stdout[-3000:]
    assert len(s["faults"]) == 3 and s["sent"] > 20 * 500 * 0.3
    assert s["lost"] == 0 and s["duplicates"] == 0 and s["judged"] + sum(s["reported"].values()) == s["sent"]
    assert s["judged"] > s["sent"] / 2
    injected, why = s["injected"], s["diagnostics"]
    # what is put while the router or the shard's worker is down reaches no detector: most, not all, rejected
    assert min(injected.values()) > 10 and why["magic"] >= injected["garbage"] / 2 and why["crc"] >= injected["crc"] / 2
    assert why.get("spoofed", 0) >= injected["spoofed"] / 4  # the rest: no_begin, once the episode closed
    assert "duplicate" not in why and "out_of_order" not in why  # no spoof was taken for a real step
