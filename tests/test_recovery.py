"""Recovery with zenoh.ext (streams/transport/advanced.py), with a real router on loopback and the shipped
model set's fast lane in process: a worker that starts late gets the open episodes' begins; steps put
while the router was down are fetched again or reported; readers cannot answer history queries (ACL);
plain publishers still get through, none of their messages lost."""

from __future__ import annotations

import dataclasses
import re
import threading
import time

import pytest
import zenoh

from marlguard.detector.live.full_lane import lanes_of
from marlguard.detector.live.service import DetectorService, ServiceConfig
from marlguard.detector.modelsets.model_set import load_model_set
from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.streams.codec.frame import encode
from marlguard.streams.transport import keys
from marlguard.streams.transport.advanced import PLAIN, RECOVERY
from marlguard.streams.transport.publish import RecordPublisher
from marlguard.streams.transport.reach import HISTORY, OUTAGE
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.source import stamp
from marlguard.streams.transport.subscribe import Received, RecordSubscriber
from marlguard.tools.lab.synthetic import synthetic_episode
from tests.conftest import free_port, start_router, stop

BLOCK = zenoh.CongestionControl.BLOCK


@pytest.fixture(scope="module")
def fast_set():
    folder = shipped_model_set_dir("spread", "soft")
    return load_model_set(folder, lanes_of(load_model_set(folder))[0])


class Running:
    """A DetectorService looping on a thread of its own until :meth:`stop` (then closed)."""

    def __init__(self, sess, models, **cfg):
        self.svc = DetectorService(sess, models, ServiceConfig(env="spread", lanes="fast", status_every_s=1e9, **cfg))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.svc.run, kwargs={"should_stop": self._stop.is_set})
        self._thread.start()

    def judged_when(self, n: int, timeout_s: float = 20.0) -> bool:
        return until(lambda: self.svc.stats.steps >= n, timeout_s)

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=30)
        self.svc.close()
        return self.svc


def until(condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)
    return condition()


def _episodes(run: str, n: int, steps: int):
    return [synthetic_episode("spread", run, e, seed=10 + e, steps=steps, execution="soft") for e in range(n)]


@pytest.mark.parametrize(("recovery", "history_steps"),
                         [(RECOVERY, False), (RECOVERY, True), (PLAIN, False)],
                         ids=["zenoh.ext", "history steps", "plain"])
def test_a_late_worker_judges_the_open_episodes(router, fast_set, recovery, history_steps):
    """Begins and the first steps of two episodes go out before the detector starts; with recovery it gets
    the begins from the generator's cache and judges every later step, the first with the gap of the three
    before its start, which it leaves to the worker it replaces (or, with ``history_steps``, every step once,
    nothing rejected); without recovery the later steps are ``no_begin`` (what recovery is for)."""
    settings = SessionSettings(connect=[router])
    eps = _episodes("late", 2, 10)
    with session(settings) as s_pub, session(settings) as s_det, \
            RecordPublisher(s_pub, "spread", "late", 1, recovery=recovery) as pub:
        for begin, pairs, _ in eps:
            pub.publish(begin)
            pub.publish_many([s for s, _ in pairs[:3]])
        pub.drain()
        det = Running(s_det, fast_set, recovery=recovery, history_steps=history_steps)
        gaps = []
        judged = det.svc.stats.verdicts
        det.svc.stats.verdicts = lambda steps, flags, sent: (gaps.extend(det.svc.tracker.open[s.run, s.episode].missing
                                                                         for s in steps), judged(steps, flags, sent))
        assert pub.wait_for_subscribers(10.0)
        for _, pairs, end in eps:
            pub.publish_many([s for s, _ in pairs[3:]])
            pub.publish(end)
        pub.drain()
        until(lambda: det.svc.stats.episodes == 2 or sum(det.svc.sub.rejects.values()) >= 16, 30.0)
        time.sleep(0.3)  # an extra verdict or reject would come now
        svc = det.stop()
    line = svc.status_line()
    if recovery.enabled:  # both begins always come back; the 3 steps before the start of each episode are
        # judged (history_steps; fetched by streams/transport/backfill.py when zenoh.ext drops them) or
        # left out, their gap reported on the first later step and the episode reported incomplete
        assert svc.recovery.recovered["begin"] == 2 and svc.stats.episodes == 2, line
        back = svc.recovery.recovered["step"]
        assert back == (0 if not history_steps else 3 * (2 - svc.stats.incomplete)), line
        assert svc.stats.steps == 14 + back and set(svc.sub.rejects) <= {"incomplete"}, line
        assert sorted(gaps) == [0] * 10 * (2 - svc.stats.incomplete) + [3] * 7 * svc.stats.incomplete, gaps
        assert history_steps or svc.stats.incomplete == 2, line
        assert f"recovered {2 + back} (begin 2, step {back}, end 0, truth 0)" in line
    else:
        assert svc.stats.steps == 0 and svc.sub.rejects == {"no_begin": 16}, svc.sub.rejects
        assert svc.recovery.total == 0


def test_live_messages_zenoh_ext_held_through_its_history_query_are_not_lost(router):
    """zenoh.ext drops a publisher's live messages it held while its history query was in flight when that
    query ends while another query of the publisher is still in flight and a later live message comes first
    (streams/transport/backfill.py; the late-worker test above lost an episode's steps and end that way). A
    queryable beside the generator's cache holds the history query 0.5 s and the late-joiner query of the
    publisher 2 s, and answers the backfill's query at once: step 2 is put during the first, step 3 after it;
    every step arrives once, in its order, the cached ones included."""
    settings = SessionSettings(connect=[router])
    begin, pairs, _ = synthetic_episode("spread", "race", 0, seed=3, steps=4, execution="soft")

    def slow(query):
        key, params = str(query.key_expr), str(query.parameters)
        if "/@adv/*/" in key and re.match(r"_sn=\.\.\d", params):  # the backfill's: ..<n>
            query.__exit__()
            return
        hold = 0.5 if key.endswith("/step/@adv/**") else 2.0  # the history query, else the late joiner's

        def answer_later():
            with query:
                time.sleep(hold)
        threading.Thread(target=answer_later, daemon=True).start()

    with session(settings) as s_pub, session(settings) as s_sub, session(settings) as s_slow, \
            RecordPublisher(s_pub, "spread", "race", 1) as pub:
        held = s_slow.declare_queryable(keys.stream_key("spread", 0, "race", "step") + "/@adv/**", slow)
        pub.publish(pairs[0][0])
        pub.publish(pairs[1][0])
        pub.drain()
        with RecordSubscriber(s_sub, [keys.env_keyexpr("spread", "step")], "test", "race", recovery=RECOVERY) as sub:
            assert pub.wait_for_subscribers(10.0)
            pub.publish(pairs[2][0])  # held by zenoh.ext: its history query is in flight
            time.sleep(1.0)
            pub.publish(pairs[3][0])  # after it, before the late-joiner query ends
            pub.drain()
            got = []
            deadline = time.monotonic() + 10.0
            while len(got) < 4 and (one := sub.get(timeout_s=max(0.0, deadline - time.monotonic()))) is not None:
                got.append(one)
            time.sleep(2.0)  # the late-joiner query ends: zenoh.ext delivers nothing more
            while (one := sub.get(timeout_s=0.3)) is not None:
                got.append(one)
            fetched = sub.backfill.fetched
        held.undeclare()
    assert [g.record.t for g in got] == [0, 1, 2, 3], [g.record.t for g in got]
    assert fetched >= 2 and not sub.rejects, (fetched, sub.rejects)  # the two cached ones at least


def test_a_router_restart_loses_nothing_silently(fast_set):
    """The router is killed mid-run and started again on its port while the generator goes on putting:
    every step put is judged or reported (a gap, an incomplete episode, an unrecovered message), and the
    steps put while the detector had no router come from the generator's cache (recovered > 0)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint)
    settings = SessionSettings(connect=[endpoint])
    eps = _episodes("restart", 16, 25)
    try:
        with session(settings) as s_pub, session(settings) as s_det, \
                RecordPublisher(s_pub, "spread", "restart", 1) as pub:
            det = Running(s_det, fast_set)
            assert pub.wait_for_subscribers(10.0)
            sent = threading.Thread(target=_publish_paced, args=(pub, eps, 250.0))
            sent.start()
            assert det.judged_when(50), "no verdicts before the fault"
            router.kill()
            router.wait()
            time.sleep(0.5)
            router = start_router(endpoint)
            sent.join(timeout=60)
            det.judged_when(16 * 25, timeout_s=20.0)
            svc = det.stop()
    finally:
        stop(router)
    line = svc.status_line()
    reported = svc.stats.incomplete + sum(svc.sub.rejects.values())
    assert svc.stats.steps == 16 * 25 or reported, line  # all judged, or what was not is reported
    assert svc.stats.steps <= 16 * 25 and svc.stats.episodes == 16, line  # each once; every episode closed
    assert svc.recovery.recovered["step"] > 0, line


def _publish_paced(pub, eps, steps_per_s: float) -> None:
    period, next_at = 1.0 / steps_per_s, time.perf_counter()
    for begin, pairs, end in eps:
        pub.publish(begin)
        for step, _ in pairs:
            pub.publish(step)
            next_at += period
            time.sleep(max(0.0, next_at - time.perf_counter()))
        pub.publish(end)
    pub.drain()


@pytest.mark.parametrize("acl", [True, pytest.param(False, marks=pytest.mark.slow)], ids=["acl", "open router"])
def test_readers_cannot_answer_history_queries(tmp_path, acl):
    """A reader (and a detector) declare queryables on the data and history keys and answer every query with
    a forged begin; a subscriber that joins late takes history. Under the marlguard ACL their queryables are
    refused at the router: only the generator's cache answers. On an open router they are asked (what the ACL
    is for); their replies carry no source info (zenoh-python cannot set it on a reply) and the recovering
    subscriber takes unnumbered messages from its plain subscription only, so they are dropped there, which a
    client that numbers its replies would get past."""
    users = tmp_path / "users.txt"
    users.write_text("gen:g-pw\ndet:d-pw\nobs:o-pw\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    extra = ("--acl", "generator=gen;detector=det;reader=obs") if acl else ()
    router = start_router(endpoint, "--users", str(users), *extra)

    def as_user(name):
        return SessionSettings(connect=[endpoint], user=name, password=f"{name[0]}-pw")

    begin, _, _ = synthetic_episode("spread", "forge", 0, seed=1, steps=3)
    forged = encode(dataclasses.replace(begin, seed=666))
    asked = []

    def answer(query):
        asked.append(str(query.key_expr))
        query.reply(keys.stream_key("spread", 0, "forge", "begin"), forged)

    try:
        with session(as_user("gen")) as s_gen, session(as_user("obs")) as s_obs, session(as_user("det")) as s_det, \
                session(as_user("det")) as s_forger, RecordPublisher(s_gen, "spread", "forge", 1) as pub:
            # (not s_det: a session's own queryables answer its queries without asking the router)
            queryables = [s.declare_queryable(k, answer) for s in (s_obs, s_forger)
                          for k in (f"{keys.ROOT}/**", f"{keys.ROOT}/**/@adv/**")]
            pub.publish(begin)
            pub.drain()
            time.sleep(0.3)
            with RecordSubscriber(s_det, [keys.env_keyexpr("spread")], "test", "late", recovery=RECOVERY) as sub:
                got = []
                while (one := sub.get(timeout_s=1.5)) is not None:
                    got.append(one)
            for q in queryables:
                q.undeclare()
    finally:
        stop(router)
    seeds = sorted(g.record.seed for g in got)
    assert seeds == [1], seeds
    assert got[0].recovered and got[0].source == str(s_gen.zid())
    assert bool(asked) != acl, asked


def test_plain_publishers_still_get_through_and_lose_nothing(router, fast_set):
    """Two plain clients without zenoh.ext put concurrently (session puts, no source info: the router stamps
    them) and a marlguard publisher with recovery off: the detector judges every step of every episode, and
    a recovering subscriber receives every message (zenoh.ext alone drops a few of the first kind)."""
    settings = SessionSettings(connect=[router])
    with session(settings) as s_a, session(settings) as s_b, session(settings) as s_det, session(settings) as s_c, \
            RecordSubscriber(s_c, [keys.env_keyexpr("spread", "step")], "test", "count", recovery=RECOVERY) as count:
        det = Running(s_det, fast_set)
        time.sleep(0.3)
        threads = [threading.Thread(target=_put_plain, args=(s, f"plain{k}", ident))
                   for k, (s, ident) in enumerate(((s_a, bytes(16)), (s_b, None)))]
        for th in threads:
            th.start()
        with RecordPublisher(s_a, "spread", "unnumbered", 1, recovery=PLAIN) as pub:
            for begin, pairs, end in _episodes("unnumbered", 2, 25):
                pub.publish(begin)
                pub.publish_many([s for s, _ in pairs])
                pub.publish(end)
        for th in threads:
            th.join()
        ok = det.judged_when(2 * 20 * 25 + 2 * 25)
        svc = det.stop()
        n = 0
        while count.get(timeout_s=1.0) is not None:
            n += 1
    assert ok and svc.stats.steps == 2 * 20 * 25 + 2 * 25 and not svc.sub.rejects, (svc.stats.steps, svc.sub.rejects)
    assert n == 2 * 20 * 25 + 2 * 25, n


def _put_plain(sess, run: str, ident: bytes | None) -> None:
    """20 episodes, one record a put, as fast as the link takes them."""
    for begin, pairs, end in _episodes(run, 20, 25):
        for rec in (begin, *(s for s, _ in pairs), end):
            kind = type(rec).__name__.lower()
            sess.put(keys.stream_key("spread", 0, run, kind), encode(rec), attachment=stamp(publisher_id=ident),
                     congestion_control=BLOCK)


def test_a_recovered_copy_makes_no_second_verdict_and_orphans_wait_for_their_begin(router, fast_set):
    """In process: a step before its begin waits and is judged once the begin comes; a recovered copy of a
    step already judged is counted stale, not judged again; an orphan whose begin never comes is reported
    ``no_begin`` after the hold."""
    begin, pairs, _ = synthetic_episode("spread", "dup", 0, seed=1, steps=4, execution="soft")
    key = keys.stream_key("spread", 0, "dup", "step")

    def got(rec, recovered=0):
        return Received(rec, key, None, 0, None, recovered)

    with session(SessionSettings(connect=[router])) as sess:
        svc = DetectorService(sess, fast_set, ServiceConfig(env="spread", lanes="fast", hold_orphans_s=0.2))
        try:
            svc.handle(got(pairs[0][0]))
            assert not svc._pending and svc.park.n == 1
            svc.handle(got(begin))
            assert len(svc._pending) == 1 and svc.recovery.held == 1
            svc.flush()
            svc.handle(got(pairs[0][0], OUTAGE))  # the same step again, through recovery
            svc.handle(got(pairs[1][0], OUTAGE))
            svc.flush()
            assert svc.stats.steps == 2 and svc.recovery.stale == 1 and svc.recovery.recovered == {"step": 1}
            svc.handle(got(dataclasses.replace(pairs[2][0], episode=7)))
            time.sleep(0.25)
            for held in svc.park.expired():
                svc.handle(held, hold=False)
            assert dict(svc.sub.rejects) == {"no_begin": 1}
        finally:
            svc.close()


def test_an_episode_left_to_the_worker_replaced_is_reported_unconfirmed(router, fast_set):
    """In process: an episode whose begin, steps and end all come from history (it ended before this worker
    joined), and one whose cached steps and end come without their begin, are left to the worker replaced;
    nothing tells this one whether that worker judged their steps, so each is reported once (a diagnostic of
    kind ``unconfirmed`` naming it), and an episode still open gets no such report."""
    eps = [synthetic_episode("spread", "left", e, seed=e, steps=3, execution="soft") for e in range(3)]
    key = keys.stream_key("spread", 0, "left", "step")

    def got(rec):
        return Received(rec, key, None, 0, None, HISTORY)

    settings = SessionSettings(connect=[router])
    with session(settings) as sess, session(settings) as s_diag, \
            RecordSubscriber(s_diag, [keys.DIAG_ALL], "test", "diag") as diag:
        svc = DetectorService(sess, fast_set, ServiceConfig(env="spread", lanes="fast", hold_orphans_s=0.2))
        try:
            time.sleep(0.3)  # the diagnostics subscription reaches the router
            (b0, p0, e0), (_, p1, e1), (b2, p2, _) = eps
            for rec in (b0, *(s for s, _ in p0), e0, *(s for s, _ in p1), e1, b2, p2[0][0]):
                svc.handle(got(rec))
            svc.flush()
            time.sleep(0.25)
            for held in svc.park.expired():
                svc.handle(held, hold=False)
            assert svc.recovery.unconfirmed == 2 and svc.stats.steps == 0 and not svc.sub.rejects, svc.status_line()
            assert "stale 9 | unconfirmed 2" in svc.status_line(), svc.status_line()
        finally:
            svc.close()
        reports = []
        while (one := diag.get(timeout_s=1.0)) is not None:
            if one.record.kind == "unconfirmed":
                reports.append((one.record.reason, one.record.message.split(" ")[1]))
    assert sorted(reports) == [("before_join", "left/0"), ("begin_gone", "left/1")], reports
