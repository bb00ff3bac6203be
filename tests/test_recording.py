"""Recordings of flagged episodes, written and read back with rerun's own reader and query API (no router)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from marlguard.detector.live.episodes import LiveEpisode
from marlguard.detector.recording.content import APPLICATION_ID, properties, summary_markdown
from marlguard.detector.recording.inspect import RecordingError, read_recording
from marlguard.detector.recording.recorder import Recorder, RecordingInfo, recording_name, write_recording
from marlguard.tools.cli import main
from marlguard.tools.lab.synthetic import synthetic_episode

INFO = RecordingInfo("spread", "ensemble", "set-1", {"ensemble": 0.5, "binary_lstm": 1.5})
FLAGGED = [4, 9, 10]
STATIC = ["/map/agents", "/map/landmarks", "/map/trails/agent_0", "/map/trails/agent_1", "/map/trails/agent_2",
          "/scores/ensemble", "/scores/ensemble/threshold", "/actions/agent_0", "/episode"]


def flagged_episode(episode: int = 3):
    """A synthetic 25-step spread episode flagged at FLAGGED, truth: agent 0, with its End."""
    begin, pairs, end = synthetic_episode("spread", "run1", episode, seed=7 + episode, attacked=True)
    rng = np.random.default_rng(episode)
    ep = LiveEpisode(begin, None, steps=[s for s, _ in pairs],
                     scores=[{n: float(rng.random()) for n in INFO.thresholds} for _ in pairs],
                     flagged_at=list(FLAGGED), blamed=[0, 1, 0], compromised=0)
    return ep, end


@pytest.fixture(autouse=True)
def strict_rerun():
    """Rerun logs a bad log call as a warning and goes on; here it must raise."""
    was = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(was)


@pytest.fixture
def written(tmp_path):
    ep, end = flagged_episode()
    path = write_recording(tmp_path / recording_name(end.run, end.episode), ep, end, INFO, compromised=0)
    return path, ep, end


def test_inspect_reports_the_episode_through_the_query_api(written):
    path, ep, end = written
    s = read_recording(path)
    assert s.steps == 25 and s.first_flag == FLAGGED[0] and [step for step, _ in s.flags] == FLAGGED
    assert s.flags[0][1] == f"step 4: flagged by ensemble (score {ep.scores[4]['ensemble']:.4g} > threshold 0.5)"
    assert s.scores == {n: (max(x[n] for x in ep.scores), INFO.thresholds[n]) for n in INFO.thresholds}
    assert s.summary == summary_markdown(ep, end, INFO, 0) and "compromised (truth) agent: 0" in s.summary
    assert set(STATIC) <= set(s.entities) and not any(e.startswith("/__properties") for e in s.entities)


def test_properties_are_readable_and_agree_with_the_summary(written):
    path, ep, end = written
    s = read_recording(path)
    assert s.properties == properties(ep, end, INFO, 0, 0)
    p = s.properties
    assert (p.run, p.episode, p.env, p.team_id, p.steps) == ("run1", 3, "spread", ep.begin.team_id, 25)
    assert (p.model_set, p.primary, p.compromised, p.blamed) == ("set-1", "ensemble", 0, 0)
    assert list(p.flagged_steps) == [step for step, _ in s.flags]
    assert dict(zip(p.models, zip(p.max_scores, p.thresholds, strict=True), strict=True)) == s.scores
    assert s.name == "episode run1/3" and s.application_id == APPLICATION_ID


def test_the_default_blueprint_is_in_the_file(written):
    path, _, _ = written
    reader = RrdReader(path)
    assert len(reader.blueprints()) == 1 and reader.blueprints()[0].application_id == APPLICATION_ID
    assert read_recording(path).views == ["actions", "flags", "map", "scores"]


def test_static_styling_is_logged_once(written):
    path, _, _ = written
    reader = RrdReader(path)
    rows = Counter()
    for chunk in reader.stream().to_chunks():
        if chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    assert all(rows[e] == 1 for e in STATIC), rows
    schema = reader.stream().collect().schema()
    for component in (rr.Points2D.descriptor_colors(), rr.Points2D.descriptor_radii(), rr.Points2D.descriptor_labels()):
        assert schema.column_for("/map/agents", component.component).is_static
    assert not schema.column_for("/map/agents", rr.Points2D.descriptor_positions().component).is_static
    assert reader.stream().collect().reader(None).count() == 1  # the static view: one row, not one per step


def test_recording_ids_are_unique_per_file_and_the_application_is_stable(tmp_path):
    ep, end = flagged_episode()
    first = read_recording(write_recording(tmp_path / "a.rrd", ep, end, INFO, 0))
    again = read_recording(write_recording(tmp_path / "b.rrd", ep, end, INFO, 0))
    assert first.recording_id != again.recording_id
    assert first.application_id == again.application_id == APPLICATION_ID
    assert (first.summary, first.flags, first.scores) == (again.summary, again.flags, again.scores)


def test_a_failed_write_leaves_nothing_and_the_cap_counts_skips(tmp_path):
    ep, end = flagged_episode()
    ep.scores[-1] = {}  # a model's score missing at the last step: the write fails halfway
    recorder = Recorder(tmp_path, per_minute=2)
    assert recorder.record(ep, end, INFO) is None and recorder.failed == 1 and "KeyError" in recorder.last_error
    assert list(tmp_path.iterdir()) == []  # no partial file, no temporary left
    good, good_end = flagged_episode(4)
    assert recorder.record(good, good_end, INFO) is not None
    assert recorder.record(good, good_end, INFO) is None and recorder.skipped == 1 and recorder.written == 1
    assert [p.name for p in tmp_path.iterdir()] == [recording_name("run1", 4)]


def test_the_inspect_command_prints_each_recording(written, capsys):
    path, ep, _ = written
    assert main(["inspect", str(path.parent)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{path.name}: ") and out[0].endswith("25 steps, first flag at step 4, 3 flagged steps")
    assert any(line.split()[:3] == ["ensemble", "max", "score"] for line in out)
    assert "  - compromised (truth) agent: 0" in out


def test_a_foreign_file_is_one_line_error(tmp_path):
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    with pytest.raises(RecordingError, match="not a readable Rerun recording"):
        read_recording(bad)
    rec = rr.RecordingStream("other", recording_id="x", send_properties=False)
    rec.save(str(tmp_path / "other.rrd"))
    rec.log("points", rr.Points2D([[0, 0]]), static=True)
    rec.flush()
    rec.disconnect()
    with pytest.raises(RecordingError, match="no /episode document"):
        read_recording(tmp_path / "other.rrd")


def test_the_disk_budget_stops_writing_and_leaves_nothing_partial(tmp_path):
    ep, end = flagged_episode()
    size = write_recording(tmp_path / "probe.rrd", ep, end, INFO, 0).stat().st_size  # counted in the budget
    recorder = Recorder(tmp_path, per_minute=60, max_bytes=int(2.5 * size))
    assert recorder.used_bytes == size
    assert recorder.record(*flagged_episode(4), INFO) is not None  # 2 of 2.5 sizes used
    assert recorder.record(*flagged_episode(5), INFO) is None and recorder.budget_reached
    assert recorder.record(*flagged_episode(6), INFO) is None  # stopped for good, even if one might fit
    assert (recorder.written, recorder.over_budget, recorder.skipped) == (1, 2, 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == [recording_name("run1", 4), "probe.rrd"]
    assert "budget reached, writing stopped" in recorder.line()
