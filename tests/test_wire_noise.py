"""A hostile client mixes bad payloads into a normal stream: the detector process keeps running, scores the
normal stream exactly as without the noise, and counts and publishes every reject under its reason."""

from __future__ import annotations

import random
import time
from collections import Counter

import zenoh

from marlguard.streams.codec.frame import encode
from marlguard.streams.records import Diagnostic
from marlguard.streams.transport import alive, keys
from marlguard.streams.transport.publish import RecordPublisher
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from marlguard.tools.lab.synthetic import synthetic_episode
from tests.conftest import stop
from tests.hostile import crafted, garbled
from tests.test_live import start_detector

EPISODES, STEPS = 4, 25
BLOCK = zenoh.CongestionControl.BLOCK


def publish_run(pub: RecordPublisher, run: str, noise=None) -> None:
    """The normal stream of ``run``; after every step one hostile payload, while any are left."""
    for e in range(EPISODES):
        begin, pairs, end = synthetic_episode("spread", run, e, seed=100 + e, steps=STEPS)
        pub.publish(begin)
        for step, truth in pairs:
            pub.publish(step)
            pub.publish(truth)
            if noise:
                noise.pop()()
        pub.publish(end)
    while noise:
        noise.pop()()


def semantic_noise(pub: RecordPublisher) -> tuple[list, Counter]:
    """Valid records of a run "evil" in an order no generator sends: (actions, reasons they earn)."""
    begin, pairs, end = synthetic_episode("spread", "evil", 0, seed=7)
    steps = [s for s, _ in pairs]
    _, other, other_end = synthetic_episode("spread", "evil", 5, seed=8)
    deception_step = synthetic_episode("deception", "evil", 0, seed=9)[1][0][0]
    evil_key = keys.stream_key("spread", 0, "evil", "step")
    seq = [(other[0][0], "no_begin"), (begin, None), (steps[0], None), (steps[2], None), (steps[2], "duplicate"),
           (steps[1], "out_of_order"), (steps[0], "out_of_order"), (_beyond(steps[3]), "field"),
           (begin, "duplicate"), (end, "incomplete"), (other_end, "no_begin")]
    actions = [lambda r=rec: pub.publish(r) for rec, _ in seq]
    actions.append(lambda: pub.session.put(evil_key, encode(deception_step), congestion_control=BLOCK))
    reasons = Counter(reason for _, reason in seq if reason) + Counter({"key_mismatch": 1})
    return actions, reasons


def _beyond(step):
    from dataclasses import replace

    return replace(step, t=STEPS + 5)


def test_noise_changes_no_verdict_and_every_reject_is_counted(router):
    settings = SessionSettings(connect=[router])
    det = start_detector(router)
    try:
        with session(settings) as s_obs, session(settings) as s_pub, session(settings) as s_evil, \
                RecordSubscriber(s_obs, [keys.env_keyexpr("spread", "verdict")], "test", "v") as verdicts, \
                RecordSubscriber(s_obs, [keys.DIAG_ALL], "test", "d") as diags:
            assert not alive.wait_for_detectors(s_pub, "spread", 1, timeout_s=30)
            good = synthetic_episode("spread", "mix", 0, seed=100, steps=STEPS)[1][0][0]
            raw = crafted(good) + garbled(good, random.Random(5), 60)
            mix_key = keys.stream_key("spread", 0, "mix", "step")
            # BLOCK, not a session put's default DROP: what is under test is what the detector does with
            # every payload, not whether the transport drops some behind the big ones under load
            noise = [lambda p=payload: s_evil.put(mix_key, p, congestion_control=BLOCK) for _, payload in raw]
            with RecordPublisher(s_evil, "spread", "evil", 1) as evil_pub:
                semantic, semantic_reasons = semantic_noise(evil_pub)
                noise += semantic[::-1]  # popped from the end: semantic records go out in their order
                random.Random(6).shuffle(noise[: len(raw)])
                with RecordPublisher(s_pub, "spread", "ref", 1) as pub:
                    publish_run(pub, "ref")
                with RecordPublisher(s_pub, "spread", "mix", 1) as pub:
                    publish_run(pub, "mix", noise)
            got = _collect(verdicts, 2 * EPISODES * STEPS + 2)
            expected_rejects = len(raw) + sum(semantic_reasons.values())
            rejects = _collect_rejects(diags, expected_rejects)
        assert det.poll() is None, "the detector died"
    finally:
        assert stop(det) == 0
    status = det.stderr.read()
    by_run = {run: {(v.episode, v.t): v for v in got if v.run == run} for run in ("ref", "mix", "evil")}
    assert len(by_run["ref"]) == len(by_run["mix"]) == EPISODES * STEPS
    for key, ref in by_run["ref"].items():
        mix = by_run["mix"][key]
        assert mix.flag == ref.flag and mix.gap == ref.gap == 0
        assert all(abs(mix.scores[m] - ref.scores[m]) <= 1e-6 for m in ref.scores)
    assert {t: v.gap for (_, t), v in by_run["evil"].items()} == {0: 0, 2: 1}  # the missing step 1 is marked
    counted = Counter(d.reason for d in rejects)
    assert sum(counted.values()) == expected_rejects
    for reason, n in Counter(r for r, _ in raw if r).items():
        assert counted[reason] >= n, (reason, counted)
    for reason, n in semantic_reasons.items():
        assert counted[reason] >= n, (reason, counted)
    assert "rejected" in status and "incomplete" in status


def _collect(sub, n, timeout_s=20.0):
    out = []
    while len(out) < n:
        got = sub.get(timeout_s=timeout_s)
        assert got is not None, f"{len(out)} of {n} arrived"
        out.append(got.record)
    assert sub.get(timeout_s=1.0) is None, "more than expected arrived"
    return out


def _collect_rejects(sub, n, timeout_s=10.0):
    out, deadline = [], time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        got = sub.get(timeout_s=1.0)
        if got is not None and isinstance(got.record, Diagnostic) and got.record.component == "detector":
            out.append(got.record)
    time.sleep(0.5)
    while (got := sub.get(timeout_s=0.2)) is not None:
        out.append(got.record)
    return out
