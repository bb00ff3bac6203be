"""Injected records on a real run's keys, with real router and detector processes on loopback.

An episode is bound to the source of its begin: well-formed steps, truth, ends and begins that another source
puts on a run's keys are rejected as ``spoofed`` and change no verdict, close no episode and make no real step
a reject. A spoofer that copies the real publisher's ids gets past that check (the documented limit); the
secured router's access-control list keeps it off the data keys altogether.

Injections are ordered against the real stream through what the detector has judged, never by sleeping:
a real step's verdict means the detector has read everything its session sent before it, and a step of
the injector's own "beacon" run, once judged, means the same for the injector's session (one session's
puts at one priority reach the detector in the order they were put).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
import time
from collections import Counter
from dataclasses import replace

import pytest
import zenoh

from marlguard.streams.codec.frame import encode
from marlguard.streams.records import Diagnostic
from marlguard.streams.transport import alive, keys
from marlguard.streams.transport.publish import KIND_OF, RecordPublisher
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.source import stamp
from marlguard.streams.transport.subscribe import RecordSubscriber
from marlguard.tools.lab.synthetic import synthetic_episode
from tests.conftest import marlguard, stop
from tests.test_live import start_detector
from tests.test_security import USERS, client, secure_router  # noqa: F401 (a fixture, used by name)
from tests.test_wire_noise import _collect_rejects

EPISODES, STEPS = 2, 25  # two: the injectors put the next episode's begin in the first, an end in the last
ID_A, ID_B = bytes(range(16)), bytes(range(16, 32))
BLOCK = zenoh.CongestionControl.BLOCK  # a session put's default (DROP) could lose an injection under load


class Plain:
    """A plain client: session puts of one record each, named by a publisher id in the attachment
    (SCHEMA.md, Keys), or anonymous without one. ``copy``: the source info and attachment to put instead
    (a spoofer that copied them off the real stream)."""

    def __init__(self, sess, publisher_id: bytes | None = None, copy=None):
        self.session, self.publisher_id, self.copy = sess, publisher_id, copy
        self.sent = 0

    def publish(self, rec) -> None:
        key = keys.stream_key("spread", 0, rec.run, KIND_OF[type(rec)])
        if self.copy is not None:
            info, attachment = self.copy
            self.session.put(key, encode(rec), source_info=info, attachment=attachment, congestion_control=BLOCK)
        else:
            self.session.put(key, encode(rec), attachment=stamp(publisher_id=self.publisher_id),
                             congestion_control=BLOCK)
        self.sent += 1


class Counting:
    """A RecordPublisher (its puts carry its session's source info) that counts what it sent."""

    def __init__(self, pub: RecordPublisher):
        self.pub, self.sent = pub, 0

    def publish(self, rec) -> None:
        self.pub.publish(rec)
        self.sent += 1


class Judged:
    """Every verdict the detector publishes, read as the test waits for particular ones."""

    def __init__(self, sub: RecordSubscriber):
        self.sub, self.verdicts = sub, []
        self._seen: set[tuple[str, int, int]] = set()

    def wait(self, run: str, episode: int, t: int, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while (run, episode, t) not in self._seen:
            assert time.monotonic() < deadline, f"no verdict of {run}/{episode} step {t}"
            got = self.sub.get(timeout_s=0.5)
            if got is not None:
                self.verdicts.append(got.record)
                self._seen.add((got.record.run, got.record.episode, got.record.t))

    def of(self, run: str) -> list:
        """The verdicts of ``run``, after reading until none has come for a second."""
        while (got := self.sub.get(timeout_s=1.0)) is not None:
            self.verdicts.append(got.record)
        return [v for v in self.verdicts if v.run == run]


class Beacon:
    """Steps of the injector's own episode: once one is judged, so is all its session put before it."""

    def __init__(self, pub: RecordPublisher, judged: Judged):
        begin, pairs, _ = synthetic_episode("spread", pub.run, 0, seed=5, steps=2 * EPISODES * STEPS + 1)
        self.pub, self.judged, self.steps, self.t = pub, judged, [s for s, _ in pairs], 0
        pub.publish(begin)

    def ping(self) -> None:
        self.pub.publish(self.steps[self.t])
        self.judged.wait(self.pub.run, 0, self.t)
        self.t += 1


def stream(real, injectors, run: str, judged: Judged, beacon: Beacon) -> None:
    """EPISODES episodes of ``run`` from ``real``; once each real step is judged, every injector puts
    well-formed records of the same episode that its generator would never send: (at step 0) the begin
    again and the next episode's begin, a step at the same t and ahead of it, a false label, (at the last
    step) the end."""
    for e in range(EPISODES):
        begin, pairs, end = synthetic_episode("spread", run, e, seed=100 + e, steps=STEPS)
        fake = [s for s, _ in synthetic_episode("spread", run, e, seed=900 + e, steps=STEPS)[1]]
        real.publish(begin)
        for t, (step, truth) in enumerate(pairs):
            real.publish(step)
            real.publish(truth)
            judged.wait(run, e, t)  # the episode is open, and bound to the real source
            for k, inj in enumerate(injectors):
                if t == 0:
                    inj.publish(begin)
                    if e + 1 < EPISODES:
                        inj.publish(replace(begin, episode=e + 1))
                inj.publish(replace(fake[t], t=min(t + k, STEPS - 1)))
                inj.publish(replace(truth, overridden=True, compromised=0, attack="synthetic", setting="white",
                                    rate=0.5))
                if t == STEPS - 1:
                    inj.publish(end)
            if injectors:
                beacon.ping()  # every injection is read before the next real record
        real.publish(end)


def test_injected_records_are_rejected_as_spoofed_and_change_nothing(router):
    """Three runs of the same episodes: ``ref`` alone; ``mix`` from a marlguard publisher with injectors
    of another session (marlguard, anonymous and a plain client's id); ``plain`` from a plain client named
    in its attachment, with injectors under another id (same session), anonymous and a marlguard publisher."""
    settings = SessionSettings(connect=[router])
    det = start_detector(router, "--truth")
    try:
        with session(settings) as s_obs, session(settings) as s_pub, session(settings) as s_evil, \
                RecordSubscriber(s_obs, [keys.env_keyexpr("spread", "verdict")], "test", "v") as verdicts, \
                RecordSubscriber(s_obs, [keys.DIAG_ALL], "test", "d") as diags, \
                RecordPublisher(s_evil, "spread", "beacon", 1) as beacon_pub:
            assert not alive.wait_for_detectors(s_pub, "spread", 1, timeout_s=30)
            judged = Judged(verdicts)
            beacon = Beacon(beacon_pub, judged)
            with RecordPublisher(s_pub, "spread", "ref", 1) as pub:
                stream(pub, [], "ref", judged, beacon)
            with RecordPublisher(s_pub, "spread", "mix", 1) as pub, RecordPublisher(s_evil, "spread", "mix", 1) as ev:
                mix = [Counting(ev), Plain(s_evil), Plain(s_evil, ID_B)]
                stream(pub, mix, "mix", judged, beacon)
            with RecordPublisher(s_evil, "spread", "plain", 1) as ev:
                plain = [Plain(s_pub, ID_B), Plain(s_evil), Counting(ev)]
                stream(Plain(s_pub, ID_A), plain, "plain", judged, beacon)
            by_run = {run: judged.of(run) for run in ("ref", "mix", "plain")}
            injected = sum(inj.sent for inj in mix + plain)
            rejects = _collect_rejects(diags, injected)
        assert det.poll() is None, "the detector died"
    finally:
        assert stop(det) == 0
    status = det.stderr.read()
    ref = {(v.episode, v.t): v for v in by_run["ref"]}
    assert len(ref) == len(by_run["ref"]) == EPISODES * STEPS
    for run in ("mix", "plain"):
        assert len(by_run[run]) == EPISODES * STEPS, run
        for v in by_run[run]:
            r = ref[v.episode, v.t]
            assert v.flag == r.flag and v.gap == r.gap == 0, (run, v)
            assert all(abs(v.scores[m] - r.scores[m]) <= 1e-6 for m in r.scores)
    counted = Counter(d.reason for d in rejects)
    assert counted == {"spoofed": injected}, counted  # no real record rejected, no episode closed incomplete
    assert f"spoofed {injected}" in status  # (the beacon's episode is left open: reported at exit)


def test_a_subscriber_names_the_source_of_each_message(router):
    """A marlguard publisher: its session's Zenoh id; a plain client: its attachment id; neither: None.
    The send time is read from either attachment."""
    settings = SessionSettings(connect=[router])
    begin, pairs, _ = synthetic_episode("spread", "src", 0, seed=1, steps=3)
    with session(settings) as s_sub, session(settings) as s_pub, \
            RecordSubscriber(s_sub, [keys.env_keyexpr("spread")], "test", "src") as sub:
        with RecordPublisher(s_pub, "spread", "src", 1) as pub:
            assert pub.wait_for_subscribers(5.0, kind="begin")
            pub.publish(begin)
            pub.publish_many([s for s, _ in pairs])  # one message: one source for its records
        Plain(s_pub, ID_A).publish(pairs[0][0])
        Plain(s_pub).publish(pairs[1][0])
        got = [sub.get(timeout_s=5.0) for _ in range(6)]
    zid = str(s_pub.zid())
    assert [g.source for g in got] == [zid] * 4 + [ID_A.hex(), None]
    assert all(g.sent_ns is not None for g in got)


def _copying_spoofer(sess, run: str):
    """Subscribes to ``run``'s steps and keeps the source info and attachment of the last one it saw, with the
    sequence number the publisher's next put will carry: a copy of a number already delivered is dropped by
    zenoh.ext as a repeat (streams/transport/advanced.py), one that takes the next number is not."""
    seen: dict = {}
    ready = threading.Event()

    def on_sample(sample):
        info = sample.source_info
        if info is not None:
            seen["copy"] = (zenoh.SourceInfo(info.source_id, info.source_sn + 1), sample.attachment)
            ready.set()

    sub = sess.declare_subscriber(keys.stream_key("spread", 0, run, "step"), on_sample)
    return sub, seen, ready


def _start_detector_as(endpoint, certs):
    env = {**os.environ, "MARLGUARD_PASSWORD": USERS["detector"]}
    proc = subprocess.Popen(marlguard("detect", "--connect", endpoint, "--tls-ca", certs["ca"], "--user", "detector",
                                      "--env", "spread", "--lanes", "fast", "--status-every", "60"), stderr=subprocess.PIPE, text=True,
                            env=env)
    line = proc.stderr.readline()
    assert "ready" in line, line + proc.stderr.read()
    return proc


def _sessions(where: str, request):
    """(detector process, real publisher's, spoofer's and observer's session settings) for ``where``."""
    if where == "open router":
        endpoint = request.getfixturevalue("router")
        plain = SessionSettings(connect=[endpoint])
        return start_detector(endpoint), plain, plain, plain
    if shutil.which("openssl") is None:
        pytest.skip("needs the openssl command")
    endpoint, certs = request.getfixturevalue("secure_router")
    reader = client(endpoint, certs, "observer", USERS["observer"])  # authenticated, may subscribe
    return _start_detector_as(endpoint, certs), client(endpoint, certs, "generator", USERS["generator"]), reader, reader


@pytest.mark.parametrize("where", ["open router", "secured router"])
def test_a_spoofer_that_copies_ids_is_stopped_only_by_the_acl(where, request):
    """The spoofer reads the real publisher's source info off the stream and puts a step ahead of the real
    ones under it, with the sequence number the real step 6 will carry. On an open router the detector cannot
    tell it from the real ones (the documented limit): zenoh.ext drops the real step 6 as a repeat of that
    number, the real steps 7 and 8 it overtook are rejected; on the secured router the spoofer, an
    authenticated reader, cannot put on data keys at all."""
    det, real_s, spoof_s, obs_s = _sessions(where, request)
    copied_through, run = where == "open router", "copied"
    try:
        with session(obs_s) as s_obs, session(real_s) as s_real, session(spoof_s) as s_spoof, \
                RecordSubscriber(s_obs, [keys.env_keyexpr("spread", "verdict")], "test", "v") as verdicts, \
                RecordSubscriber(s_obs, [keys.DIAG_ALL], "test", "d") as diags:
            assert not alive.wait_for_detectors(s_real, "spread", 1, timeout_s=30)
            spy, seen, ready = _copying_spoofer(s_spoof, run)
            judged = Judged(verdicts)
            with RecordPublisher(s_real, "spread", run, 1) as pub:
                assert pub.wait_for_subscribers(5.0)
                _stream_with_copies(pub, s_spoof, judged, (seen, ready), copied_through)
            spy.undeclare()
            got = judged.of(run)
            # passed through, the copy is judged as step 8; the real step 6 is dropped, 7 and 8 are rejected
            damage = Counter(out_of_order=EPISODES, duplicate=EPISODES, incomplete=EPISODES)
            rejects = Counter(d.reason for d in _collect_rejects(diags, damage.total() if copied_through else 1,
                                                                 timeout_s=10.0 if copied_through else 2.0)
                              if isinstance(d, Diagnostic) and d.component == "detector")
        assert det.poll() is None, "the detector died"
    finally:
        assert stop(det) == 0
    judged_steps = Counter((v.episode, v.t) for v in got)
    expected = {(e, t) for e in range(EPISODES) for t in range(STEPS) if not (copied_through and t in (6, 7))}
    assert set(judged_steps) == expected and set(judged_steps.values()) == {1}
    if copied_through:  # the documented limit: copied ids pass the source check
        assert rejects == damage, rejects
        assert sorted(v.gap for v in got if v.t == 8) == [2] * EPISODES
    else:
        assert not rejects, rejects
        assert all(v.gap == 0 for v in got)


def _stream_with_copies(pub, s_spoof, judged, spied, copied_through: bool) -> None:
    """The real episodes; once each episode's step 5 is judged, the spoofer puts a step 8 under the ids its
    subscriber copied (``spied``: what it saw, and the event set when it has)."""
    seen, ready = spied
    for e in range(EPISODES):
        begin, pairs, end = synthetic_episode("spread", pub.run, e, seed=100 + e, steps=STEPS)
        pub.publish(begin)
        for t, (step, _) in enumerate(pairs):
            pub.publish(step)
            if t == 5:
                judged.wait(pub.run, e, 5)
                assert ready.wait(5.0), "the spoofer saw no step"
                Plain(s_spoof, copy=seen["copy"]).publish(replace(step, t=8))
                if copied_through:
                    judged.wait(pub.run, e, 8)  # the copy was judged before the real step 6 goes out
        pub.publish(end)
