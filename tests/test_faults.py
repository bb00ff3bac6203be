"""Process faults with real processes on loopback: nothing open is forgotten, nothing closes silently."""

from __future__ import annotations

import signal
import subprocess
import time

from marlguard.streams.records import Diagnostic, End, Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from tests.conftest import marlguard, stop
from tests.test_live import start_detector


def start_synth(router, run, rate=250, wait=20):
    return subprocess.Popen(marlguard("synth", "--connect", router, "--episodes", "100000", "--rate", str(rate),
                                      "--run", run, "--wait", str(wait)), stderr=subprocess.PIPE, text=True)


def watch(router):
    """One subscriber for verdicts, diagnostics and ends (the test's view of what happened)."""
    sess = session(SessionSettings(connect=[router]))
    s = sess.__enter__()
    sub = RecordSubscriber(s, [keys.env_keyexpr("spread", "verdict"), keys.env_keyexpr("spread", "end"), keys.DIAG_ALL],
                           "test", "faults")
    return sess, sub


def drain(sub, until, timeout_s=10.0):
    """Records until ``until(records)`` holds or the timeout passes; then whatever is left."""
    out, deadline = [], time.monotonic() + timeout_s
    while not until(out) and time.monotonic() < deadline:
        got = sub.get(timeout_s=0.2)
        if got is not None:
            out.append(got.record)
    tail = time.monotonic() + 1.0  # stragglers, bounded: a live generator never stops sending
    while time.monotonic() < tail and (got := sub.get(timeout_s=0.5)) is not None:
        out.append(got.record)
    return out


def incomplete(records):
    return [r for r in records if isinstance(r, Diagnostic) and r.reason == "incomplete"]


def accounted(records, run):
    """Every episode with a verdict ended, or was reported incomplete: (unaccounted episodes, incomplete ones)."""
    scored = {r.episode for r in records if isinstance(r, Verdict) and r.run == run}
    ended = {r.episode for r in records if isinstance(r, End) and r.run == run}
    closed = {int(r.message.split(f"{run}/")[1].split()[0]) for r in incomplete(records) if f" {run}/" in r.message}
    return scored - ended - closed, closed


def test_a_killed_generator_leaves_no_episode_open(router):
    det = start_detector(router, "--episode-timeout", "120")
    sess, sub = watch(router)
    try:
        gen = start_synth(router, "killed")
        time.sleep(3.0)
        gen.kill()
        gen.wait()
        records = drain(sub, lambda rs: bool(incomplete(rs)), timeout_s=10)
        missing, closed = accounted(records, "killed")
        assert closed and not missing
        assert all("liveliness" in r.message for r in incomplete(records))
        assert det.poll() is None
    finally:
        sub.close()
        sess.__exit__(None, None, None)
        assert stop(det) == 0
    assert "incomplete" in det.stderr.read()


def test_a_hung_generator_times_out(router):
    det = start_detector(router, "--episode-timeout", "1")
    sess, sub = watch(router)
    gen = start_synth(router, "hung")
    try:
        time.sleep(3.0)
        gen.send_signal(signal.SIGSTOP)  # still connected, holds its token, sends nothing
        t0 = time.monotonic()
        records = drain(sub, lambda rs: bool(incomplete(rs)), timeout_s=8)
        assert time.monotonic() - t0 < 6
        missing, closed = accounted(records, "hung")
        assert len(closed) == 1 and not missing
        assert "no step for" in incomplete(records)[0].message
    finally:
        gen.send_signal(signal.SIGCONT)
        gen.kill()
        gen.wait()
        sub.close()
        sess.__exit__(None, None, None)
        assert stop(det) == 0


def test_a_stopped_detector_reports_its_open_episodes(router):
    det = start_detector(router)
    sess, sub = watch(router)
    gen = start_synth(router, "stopped")
    try:
        judging = drain(sub, lambda rs: any(isinstance(r, Verdict) for r in rs), timeout_s=60)
        assert stop(det) == 0  # Ctrl-C while episodes are open
        records = judging + drain(sub, lambda rs: bool(incomplete(rs)), timeout_s=5)
        missing, closed = accounted(records, "stopped")
        assert closed and not missing
        assert all("the detector stopped" in r.message for r in incomplete(records))
    finally:
        gen.kill()
        gen.wait()
        sub.close()
        sess.__exit__(None, None, None)
        stop(det)


def test_a_slow_detector_lags_visibly_and_loses_nothing(router):
    """A burst far above the detector's speed: its queue fills (backpressure holds the publisher back), the
    status line shows the lag, and every step still gets exactly one verdict."""
    det = start_detector(router, "--status-every", "0.3")
    sess, sub = watch(router)
    try:
        res = subprocess.run(marlguard("synth", "--connect", router, "--episodes", "300", "--run", "burst"),
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        records = drain(sub, lambda rs: sum(isinstance(r, Verdict) for r in rs) >= 300 * 25, timeout_s=60)
    finally:
        sub.close()
        sess.__exit__(None, None, None)
        assert stop(det) == 0
    verdicts = [(r.episode, r.t) for r in records if isinstance(r, Verdict)]
    assert len(verdicts) == len(set(verdicts)) == 300 * 25
    # The backlog the detector met (messages waiting behind the one it read), not the queue at the instant a
    # status line is written, which is empty whenever the detector has just caught up.
    peaks = [int(line.split("(peak ")[1].split(")")[0]) for line in det.stderr.read().splitlines() if "(peak " in line]
    assert max(peaks) > 0


def test_a_restarted_router_is_rejoined_and_the_gap_reported(tmp_path):
    """Router killed mid-stream and restarted on its port: generator and detector reconnect by themselves;
    the generator held its records while no detector was reachable; what broke is reported, not lost."""
    from tests.conftest import free_port, start_router

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint)
    det = start_detector(endpoint)
    gen = subprocess.Popen(marlguard("synth", "--connect", endpoint, "--episodes", "160", "--rate", "400",
                                     "--run", "reroute", "--hold-detectors", "60"), stderr=subprocess.PIPE, text=True)
    try:
        sess, sub = watch(endpoint)  # kill the router only once verdicts flow (start-up varies with load)
        assert drain(sub, lambda rs: any(isinstance(r, Verdict) for r in rs), timeout_s=30)
        sub.close()
        sess.__exit__(None, None, None)
        assert gen.poll() is None, "the generator finished before the fault"
        router.kill()
        router.wait()
        time.sleep(1.0)
        router = start_router(endpoint)
        sess, sub = watch(endpoint)
        assert gen.wait(timeout=120) == 0
        records = drain(sub, lambda rs: any(isinstance(r, End) and r.episode == 159 for r in rs), timeout_s=20)
        assert det.poll() is None, "the detector died with the router"
        sub.close()
        sess.__exit__(None, None, None)
    finally:
        gen.kill()
        stop(det)
        stop(router)
    status = det.stderr.read().strip().splitlines()[-1]
    judged = int(status.split(" steps |")[0].split()[-1])
    # Either the hold bridged the outage (every step judged) or the detector reported what broke.
    assert judged == 160 * 25 or "incomplete" in status, status
    log = gen.stderr.read()
    assert "holding" in log and "went out while" not in log, log
    late = {r.episode for r in records if isinstance(r, Verdict)}
    assert 159 in late, "no verdicts after the restart"
