"""The recorder as a process of its own (`marlguard record`): real router, generator, detector and recorders.

One run serves the first tests: two generators (clean and attacked episodes), a detector in this process that
keeps each episode's steps and scores (so the test can write the recording the detector itself used to write),
and three recorders beside it: without limits (the default rule: alarmed episodes), and with the older rule (any
flagged step) a per-minute cap and a small disk budget.
"""

from __future__ import annotations

import re
import signal
import subprocess
import time
from dataclasses import replace

import pytest

from marlguard.detector.live.service import DetectorService, ServiceConfig
from marlguard.detector.modelsets.model_set import fast_lane_names, load_model_set
from marlguard.detector.modelsets.shipped import shipped_model_set_dir
from marlguard.detector.recording.inspect import read_recording
from marlguard.detector.recording.recorder import MB, recording_name, write_recording
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.records import Verdict
from marlguard.streams.transport import keys
from marlguard.streams.transport.session import SessionSettings, session
from marlguard.streams.transport.subscribe import RecordSubscriber
from tests.conftest import free_port, marlguard, start_router, stop

CLEAN, ATTACKED = 10, 4
BUDGET_MB = 0.3  # room for two or three recordings of a 25-step episode, not for all flagged ones
SUMMARY = re.compile(r"(\d+) episodes seen, (\d+) alarmed, (\d+) flagged, recording \w+ ones: (\d+) recordings "
                     r"written, (\d+) skipped over the per-minute cap, (\d+) over the disk budget, (\d+) failed, "
                     r"(\d+) incomplete episodes")


def start_recorder(endpoint, folder, *extra):
    proc = subprocess.Popen(marlguard("record", "--connect", endpoint, "--rerun-dir", str(folder), "--truth",
                                      "--lanes", "fast", "--status-every", "0.5", *extra), stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    assert "ready" in line, line + proc.stderr.read()
    return proc


def generator(endpoint, run, rate, episodes, *extra):
    return subprocess.Popen(marlguard("generate", "--connect", endpoint, "--env", "spread", "--episodes", str(episodes),
                                      "--attack", "random" if rate else "none", "--rate", str(rate), "--run", run,
                                      "--seed-range", "detector_test", "--batch", "8", "--wait-detectors", "60", *extra),
                            stderr=subprocess.PIPE, text=True)


def summary_of(stderr: str) -> dict[str, int]:
    found = SUMMARY.search(stderr)
    assert found, stderr[-2000:]
    names = ("seen", "alarmed", "flagged", "written", "over_cap", "over_budget", "failed", "incomplete")
    return dict(zip(names, map(int, found.groups()), strict=True))


def capture_closed(service) -> dict:
    """(run, episode) -> (the detector's episode state, its end), taken as the detector closes each episode."""
    closed, close = {}, service._close

    def capturing(rec, key):
        ep = service.tracker.open.get((rec.run, rec.episode))
        close(rec, key)
        closed[(rec.run, rec.episode)] = (ep, rec)

    service._close = capturing
    return closed


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("record")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint)
    folders = {name: tmp / name for name in ("all", "capped", "budget")}
    recorders = {"all": start_recorder(endpoint, folders["all"]),
                 "capped": start_recorder(endpoint, folders["capped"], "--max-recordings", "2", "--record-flagged"),
                 "budget": start_recorder(endpoint, folders["budget"], "--max-disk", str(BUDGET_MB), "--record-flagged")}
    folder = shipped_model_set_dir("spread", DEFAULT_EXECUTION)
    models = load_model_set(folder, fast_lane_names(folder))
    try:
        with session(SessionSettings(connect=[endpoint])) as sess:
            # the fast lane only (the verdicts' models): what the detector keeps of an episode is its verdicts'
            service = DetectorService(sess, models, ServiceConfig(truth=True, keep_steps=True, status_every_s=60,
                                                                  lanes="fast"))
            closed = capture_closed(service)
            gens = [generator(endpoint, "clean", 0.0, CLEAN), generator(endpoint, "attacked", 0.5, ATTACKED)]
            deadline = time.monotonic() + 180
            service.run(should_stop=lambda: len(closed) >= CLEAN + ATTACKED or time.monotonic() > deadline)
            service.close()
            for g in gens:
                assert g.wait(timeout=60) == 0, g.stderr.read()
        errors = {}
        for name, proc in recorders.items():
            assert stop(proc, timeout=30) == 0
            errors[name] = proc.stderr.read()
    finally:
        for proc in recorders.values():
            if proc.poll() is None:
                proc.kill()
        stop(router)
    assert len(closed) == CLEAN + ATTACKED
    return {"tmp": tmp, "folders": folders, "stderr": errors, "closed": closed, "models": service.fast}


def flagged_of(run) -> set[tuple[str, int]]:
    return {key for key, (ep, _) in run["closed"].items() if ep.flagged_at}


def alarmed_of(run) -> set[tuple[str, int]]:
    return {key for key, (ep, _) in run["closed"].items() if ep.alarm is not None}


def test_recordings_exist_exactly_for_the_alarmed_episodes(run):
    alarmed, flagged = alarmed_of(run), flagged_of(run)
    assert 0 < len(alarmed) < CLEAN + ATTACKED  # some alarmed, some not: the rule is tested both ways
    files = {p.name for p in run["folders"]["all"].glob("*")}
    assert files == {recording_name(*key) for key in alarmed}  # no temporaries left either
    s = summary_of(run["stderr"]["all"])
    assert s == {"seen": CLEAN + ATTACKED, "alarmed": len(alarmed), "flagged": len(flagged), "written": len(alarmed),
                 "over_cap": 0, "over_budget": 0, "failed": 0, "incomplete": 0}
    status = [line for line in run["stderr"]["all"].splitlines() if "marlguard record: episodes " in line]
    assert status and f"{len(alarmed)} alarmed" in status[-1]


def test_a_recording_holds_what_the_detector_itself_wrote(run):
    own = run["tmp"] / "detector"
    for key in sorted(alarmed_of(run)):
        ep, end = run["closed"][key]
        name = recording_name(*key)
        theirs = read_recording(write_recording(own / name, ep, end, run["models"], ep.compromised))
        ours = read_recording(run["folders"]["all"] / name)
        assert ours.recording_id != theirs.recording_id
        assert replace(ours, path=None, recording_id="") == replace(theirs, path=None, recording_id="")
        assert ours.properties.compromised == ep.compromised and ours.steps == len(ep.steps) == 25
    attacked = [read_recording(p) for p in run["folders"]["all"].glob("episode-attacked-*.rrd")]
    assert attacked and all("compromised (truth) agent: 0" in r.summary for r in attacked)


def test_the_per_minute_cap_is_honoured_and_counted(run):
    flagged = len(flagged_of(run))
    assert flagged > 2
    assert len(list(run["folders"]["capped"].glob("*.rrd"))) == 2
    s = summary_of(run["stderr"]["capped"])
    assert (s["flagged"], s["written"], s["over_cap"], s["over_budget"]) == (flagged, 2, flagged - 2, 0)


def test_the_disk_budget_is_honoured_and_said(run):
    flagged = len(flagged_of(run))
    files = list(run["folders"]["budget"].glob("*"))
    assert sum(p.stat().st_size for p in files) <= BUDGET_MB * MB
    s = summary_of(run["stderr"]["budget"])
    assert s["written"] == len(files) and s["over_budget"] > 0 and s["written"] + s["over_budget"] == flagged
    err = run["stderr"]["budget"]
    assert f"the disk budget of {BUDGET_MB:g} MB was reached: writing stopped" in err  # the summary
    status = [line for line in err.splitlines() if "marlguard record: episodes " in line]
    assert status and "budget reached, writing stopped" in status[-1]


def test_killing_the_recorder_mid_run_leaves_the_verdicts_alone(router, tmp_path):
    det = subprocess.Popen(marlguard("detect", "--connect", router, "--env", "spread", "--rerun-dir", str(tmp_path),
                                     "--lanes", "fast", "--status-every", "60"), stderr=subprocess.PIPE, text=True)
    lines = [det.stderr.readline()]
    while lines[-1] and not ("marlguard detect:" in lines[-1] and "ready" in lines[-1]):
        lines.append(det.stderr.readline())
    assert lines[-1], "".join(lines)
    pid = int(re.search(r"marlguard record, pid (\d+)", "".join(lines)).group(1))
    expected = 40 * 25
    try:
        with session(SessionSettings(connect=[router])) as sess, \
                RecordSubscriber(sess, [keys.env_keyexpr("spread", "verdict")], "test", "t") as sub:
            gen = generator(router, "killed", 0.5, 40, "--steps-per-s", "400")
            verdicts = [sub.get(timeout_s=60.0) for _ in range(100)]
            subprocess.run(["kill", "-KILL", str(pid)], check=True)  # mid-run: 100 of 1000 steps judged
            while len(verdicts) < expected and (got := sub.get(timeout_s=20.0)) is not None:
                verdicts.append(got)
            assert gen.wait(timeout=60) == 0, gen.stderr.read()
        assert det.poll() is None
    finally:
        assert stop(det, signal.SIGINT, timeout=30) == 0
    records = [v.record for v in verdicts if v is not None]
    assert len(records) == expected and all(isinstance(v, Verdict) and v.gap == 0 for v in records)
    assert len({(v.episode, v.t) for v in records}) == expected
    assert f"pid {pid}) exited with code -9: no more recordings" in det.stderr.read()


def test_an_episode_is_assembled_in_step_order_and_settles_when_judged():
    from marlguard.detector.recording.assembly import EpisodeAssembler, should_record
    from marlguard.streams.records import Alarm
    from marlguard.tools.lab.synthetic import synthetic_episode

    begin, pairs, end = synthetic_episode("spread", "r", 1, seed=3, steps=5)
    asm = EpisodeAssembler("set", grace_s=5.0)
    asm.add(begin, 0.0)
    for step, _ in reversed(pairs):
        asm.add(step, 0.0)
    asm.add(end, 0.0)

    def verdict(t, flag=False, model_set="set"):
        return Verdict("r", 1, t, {"m": float(t)}, flag, model_set, attributed=1 if flag else -1)

    for t in range(4):
        asm.add(verdict(t, flag=t == 2), 0.0)
    asm.add(verdict(4, flag=True, model_set="other"), 0.0)  # another set's verdict: not this recording's
    assert asm.settle(1.0) == [] and asm.foreign["other"] == 1  # step 4 still waits for its verdict
    asm.add(Alarm("r", 1, 2, "m", "cusum", 3.0, 2.0, 1, "other"), 0.0)  # another set's alarm: not this one's
    assert asm.foreign["other"] == 2
    [ep] = asm.settle(5.0)  # the grace passed: settled with what it has
    assert should_record(ep, "flagged") and not should_record(ep) and ep.missing() == "1 steps without a verdict"
    alarm = Alarm("r", 1, 3, "m", "cusum", 3.0, 2.0, 1, "set")
    asm.add(alarm, 5.0)  # settled: no longer assembled, counted unmatched
    assert asm.unmatched["alarm"] == 1 and ep.alarm is None
    ep.alarm = alarm
    assert should_record(ep)  # the default rule: alarmed
    content = ep.content()
    assert [s.t for s in content.steps] == [0, 1, 2, 3] and content.scores == [{"m": float(t)} for t in range(4)]
    assert (content.flagged_at, content.blamed) == ([2], [1])
    asm.add(verdict(4), 6.0)
    assert asm.unmatched["verdict"] == 1  # late: its episode was settled


def test_an_ended_episode_waits_for_a_lagging_detector_that_is_still_judging():
    """A detector far behind keeps publishing verdicts of other episodes: the ended episode is not given up at
    the grace after its end, only once the detector is silent for the grace, or at the longest wait."""
    from marlguard.detector.recording.assembly import EpisodeAssembler
    from marlguard.tools.lab.synthetic import synthetic_episode

    asm = EpisodeAssembler("set", grace_s=5.0, max_wait_s=30.0)
    for run in ("a", "b"):
        begin, pairs, end = synthetic_episode("spread", run, 1, seed=3, steps=3)
        for rec in (begin, *(s for s, _ in pairs), end):
            asm.add(rec, 0.0)
    settled = []
    for now in range(1, 20):  # the detector judges slowly, one verdict a second (run b's, then others')
        asm.add(Verdict("b" if now < 4 else "z", 1, now % 3, {"m": 0.0}, False, "set"), float(now))
        settled += [ep.begin.run for ep in asm.settle(float(now))]
    assert settled == ["b"]  # b is judged whole; run a waits: the detector is busy, not silent
    assert asm.settle(23.0) == []
    [ep] = asm.settle(24.0)  # silent for 5 s: run a is given up without its verdicts
    assert ep.begin.run == "a" and ep.missing() == "3 steps without a verdict"
    alive = [True]
    asm2 = EpisodeAssembler("set", grace_s=5.0, max_wait_s=30.0, detector_alive=lambda: alive[0])
    begin, pairs, end = synthetic_episode("spread", "a", 1, seed=3, steps=3)
    for rec in (begin, *(s for s, _ in pairs), end):
        asm2.add(rec, 0.0)
    asm2.add(Verdict("z", 9, 0, {"m": 0.0}, False, "set"), 1.0)  # it has started (judging others)
    for now in range(2, 30):  # silent for 28 s, but alive (a detector judging its backlog in big batches)
        assert asm2.settle(float(now)) == []
    assert len(asm2.settle(30.0)) == 1  # the longest wait
    asm3 = EpisodeAssembler("set", grace_s=5.0, max_wait_s=30.0)  # no verdict yet at all: a detector starting up
    for rec in (begin, *(s for s, _ in pairs), end):
        asm3.add(rec, 0.0)
    assert asm3.settle(29.0) == [] and len(asm3.settle(30.0)) == 1
