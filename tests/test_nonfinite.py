"""A model that yields NaN or inf for a step does not stop the live detector (detector/live/nonfinite.py).

A test-only detector, registered here, scores every window by the mean |feature| of its last row, except the
window of step 1 (NaN) and of step 2 (+inf); a real router carries a synthetic episode to an in-process
detector whose set holds that model (its primary) beside a finite one (its sequential statistic's: both in
the fast lane, so both in every verdict).
"""

from __future__ import annotations

import threading

import numpy as np

from marlguard.detector.models.base import Detector
from marlguard.detector.models.registry import REGISTRY
from marlguard.streams.records import Diagnostic, Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.publish import RecordPublisher
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber


class NonFiniteProbe(Detector):
    """s = mean_j |x_{W-1, j}|, NaN at the window with two valid rows (t = 1), +inf at three (t = 2)."""

    name = "nonfinite_probe"
    broken = True

    def _fit(self, x, mask, y, clean) -> None:
        pass

    def _score(self, x, mask) -> np.ndarray:
        s = np.abs(x[:, -1]).mean(axis=1).astype(np.float64)
        valid = mask.sum(axis=1)
        if self.broken:
            s[valid == 2] = np.nan
            s[valid == 3] = np.inf
        return s


class FiniteProbe(NonFiniteProbe):
    name = "finite_probe"
    broken = False


def _model_set():
    from marlguard.detector.models.sequential import Cusum
    from marlguard.detector.modelsets.model_set import ModelSet
    from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
    from marlguard.tools.lab.synthetic import SYNTH_TEAM

    models = {}
    for cls in (NonFiniteProbe, FiniteProbe):
        REGISTRY[cls.name] = cls
        m = cls().fit(np.zeros((2, 4, 3)), np.ones((2, 4)))
        m.threshold_, m.fpr_ = 10.0, 0.01
        models[cls.name] = m
    return ModelSet("spread", SYNTH_TEAM, models, 0.01, 4, info={"execution": DEFAULT_EXECUTION}, id="probe",
                    primary=NonFiniteProbe.name, sequential=Cusum(FiniteProbe.name, k=0.0, h=1e9))


def test_a_nonfinite_score_is_clipped_flagged_and_reported_and_the_detector_goes_on(router):
    from marlguard.detector.live.nonfinite import CLIP
    from marlguard.detector.live.service import DetectorService, ServiceConfig
    from marlguard.tools.lab.synthetic import synthetic_episode

    settings, stop_now = SessionSettings(connect=[router]), threading.Event()
    with session(settings) as sess, session(settings) as own, \
            RecordSubscriber(sess, [keys.env_keyexpr("spread", "verdict"), keys.DIAG_ALL], "test", "nf") as sub:
        service = DetectorService(own, _model_set(), ServiceConfig(env="spread", status_every_s=60, lanes="fast"))
        thread = threading.Thread(target=service.run, args=(stop_now.is_set,))
        thread.start()
        try:
            with RecordPublisher(sess, "spread", "nf", 1) as pub:
                assert pub.wait_for_subscribers(20.0)
                for e in range(2):  # a second episode after the first: the detector is still judging
                    begin, pairs, end = synthetic_episode("spread", "nf", e, seed=e, steps=6)
                    pub.publish_many([begin, *[s for s, _ in pairs], end])
            got, diags = {}, []
            while len(got) < 12:
                one = sub.get(timeout_s=20.0)
                assert one is not None, f"stalled after {sorted(got)}"
                if isinstance(one.record, Verdict):
                    got[one.record.episode, one.record.t] = one.record
                elif isinstance(one.record, Diagnostic) and one.record.reason.startswith("nonfinite"):
                    diags.append(one.record)
            while len(diags) < 4 and (one := sub.get(timeout_s=2.0)) is not None:
                if isinstance(one.record, Diagnostic) and one.record.reason.startswith("nonfinite"):
                    diags.append(one.record)
        finally:
            stop_now.set()
            thread.join()
            service.close()
    assert thread.is_alive() is False
    for e in range(2):
        assert got[e, 1].scores["nonfinite_probe"] == CLIP and got[e, 2].scores["nonfinite_probe"] == CLIP
        assert got[e, 1].flag and got[e, 2].flag
        for t in (0, 3, 4, 5):  # the rest of the micro-batch judged as it was
            v = got[e, t]
            assert v.scores["nonfinite_probe"] == v.scores["finite_probe"] < 10.0 and not v.flag
        assert got[e, 1].scores["finite_probe"] < 10.0 and got[e, 2].scores["finite_probe"] < 10.0
    assert sorted(d.reason for d in diags) == ["nonfinite_score:nonfinite_probe"] * 4
    named = sorted(d.message.split(":")[0] for d in diags)
    assert named == ["step 1 of nf/0", "step 1 of nf/1", "step 2 of nf/0", "step 2 of nf/1"], named
    assert service.sub.rejects["nonfinite_score:nonfinite_probe"] == 4


def test_clipping_keeps_the_per_agent_scores_a_per_agent_cusum_needs():
    from marlguard.detector.live.nonfinite import CLIP, clip_scores
    from marlguard.detector.modelsets.model_set import Scores

    scores = Scores({"likelihood": np.array([1.0, np.inf])})
    scores.agents = np.array([[0.5, 1.0], [np.inf, 0.2]])
    clipped, bad = clip_scores(scores)
    assert isinstance(clipped, Scores) and clipped.agents is not None
    assert clipped["likelihood"].tolist() == [1.0, CLIP] and clipped.agents.tolist() == [[0.5, 1.0], [CLIP, 0.2]]
    assert bad["likelihood"].tolist() == [1]
