"""Rerun recordings of flagged episodes: what the agents did and why the episode was flagged.

One ``.rrd`` per flagged episode, written whole or not at all (temporary file, then rename), on one
timeline ``step`` = the episode step (no wall-clock timeline, no start-time property, so the content is
reproducible). It holds:

- ``map/landmarks`` (the target marked) and ``map/agents`` per step, ``map/trails/<agent>`` trajectories,
  the blamed (or, with truth, the compromised) agent drawn in red;
- ``scores/<model>`` per step with ``scores/<model>/threshold``;
- ``actions/<agent>``: the five components of every agent's executed action per step;
- ``log``: one event per flagged step; ``episode``: a summary document (why, first flag, model set);
- a blueprint laying out map, scores, actions and log.

Only flagged episodes are recorded, and only when they end, so unflagged ones cost no Rerun memory; a cap
on recordings per minute keeps disks safe (skipped ones are counted, never silently).
"""

from __future__ import annotations

import multiprocessing
import queue
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from marlguard.streams.artifacts import atomic_path
from marlguard.streams.envspec import ACTION_NAMES, env_spec

RED, BLUE, GREY, GOLD = [230, 60, 60], [70, 130, 230], [150, 150, 150], [240, 190, 40]


def recording_name(run: str, episode: int) -> str:
    return f"episode-{run}-{episode}.rrd"


@dataclass(frozen=True)
class RecordingInfo:
    """What a recording needs to know of the model set (small and picklable, unlike the models)."""

    env: str
    primary: str
    id: str
    thresholds: dict[str, float]

    @classmethod
    def of(cls, models) -> RecordingInfo:
        if isinstance(models, RecordingInfo):
            return models
        return cls(models.env, models.primary, models.id, {n: float(m.threshold_) for n, m in models.models.items()})


def write_recording(path: Path, ep, end, models, compromised: int = -1) -> Path:
    """Writes the recording of one finished episode (``ep``: a LiveEpisode with steps and scores; ``models``
    the model set or its RecordingInfo)."""
    with atomic_path(path) as tmp:  # whole or not at all
        _save_episode(tmp, ep, end, RecordingInfo.of(models), compromised)
    return path


def _save_episode(tmp: Path, ep, end, models: RecordingInfo, compromised: int) -> None:
    """Logs the episode (see the module's docstring for what) into a recording saved at ``tmp``."""
    steps = ep.steps
    t = np.array([s.t for s in steps])
    spec = env_spec(models.env)
    blamed = compromised if compromised >= 0 else _most_blamed(ep)
    rec = rr.RecordingStream("marlguard", recording_id=f"{end.run}-{end.episode}", send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(str(tmp))
    idx = [rr.TimeColumn("step", sequence=t)]
    pos = np.stack([s.agent_pos for s in steps])  # (T, N, 2)
    colors = np.array([RED if i == blamed else BLUE for i in range(spec.n_agents)], np.uint8)
    rec.send_columns("map/agents", indexes=idx, columns=rr.Points2D.columns(
        positions=pos.reshape(-1, 2), colors=np.tile(colors, (len(t), 1)), radii=np.full(len(t) * spec.n_agents, 0.05),
        labels=list(spec.agents) * len(t)).partition([spec.n_agents] * len(t)))
    lm = steps[0].landmark_pos
    target = steps[0].target
    rec.log("map/landmarks", rr.Points2D(lm, radii=0.05, colors=[GOLD if k == target else GREY for k in range(len(lm))],
                                         labels=["target" if k == target else f"landmark {k}" for k in range(len(lm))]),
            static=True)
    for i, name in enumerate(spec.agents):
        rec.log(f"map/trails/{name}", rr.LineStrips2D([pos[:, i]], colors=[colors[i]]), static=True)
    for name in models.thresholds:
        values = np.array([s[name] for s in ep.scores])
        rec.send_columns(f"scores/{name}", indexes=idx, columns=rr.Scalars.columns(scalars=values))
        rec.send_columns(f"scores/{name}/threshold", indexes=idx,
                         columns=rr.Scalars.columns(scalars=np.full(len(t), models.thresholds[name])))
    actions = np.stack([s.actions for s in steps])  # (T, N, 5)
    for i, name in enumerate(spec.agents):
        rec.send_columns(f"actions/{name}", indexes=idx, columns=rr.Scalars.columns(scalars=actions[:, i]))
        rec.log(f"actions/{name}", rr.SeriesLines(names=list(ACTION_NAMES)), static=True)
    primary = models.primary
    for step in ep.flagged_at:
        rec.set_time("step", sequence=step)
        score = ep.scores[int(np.flatnonzero(t == step)[0])][primary]
        rec.log("log", rr.TextLog(f"step {step}: flagged by {primary} (score {score:.4g} > threshold "
                                  f"{models.thresholds[primary]:.4g})", level="WARN"))
    rec.log("episode", rr.TextDocument(_summary(ep, end, models, blamed), media_type="text/markdown"), static=True)
    rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial2DView(origin="map", name="map"),
        rrb.Vertical(rrb.TimeSeriesView(origin="scores", name="scores"), rrb.TimeSeriesView(origin="actions", name="actions"),
                     rrb.Horizontal(rrb.TextLogView(origin="log", name="flags"), rrb.TextDocumentView(origin="episode"))),
        column_shares=[1, 1])))
    rec.flush()
    rec.disconnect()


def _most_blamed(ep) -> int:
    """The agent the detector blamed most often at flagged steps (-1 if it never named one)."""
    named = [b for b in ep.blamed if b >= 0]
    return int(np.bincount(named).argmax()) if named else -1


def _summary(ep, end, models, blamed: int) -> str:
    first = ep.flagged_at[0]
    return (f"# episode {end.run}/{end.episode}\n\n"
            f"- flagged at {len(ep.flagged_at)} of {len(ep.steps)} steps, first at step {first}\n"
            f"- flagged by: {models.primary} (threshold {models.thresholds[models.primary]:.4g}, "
            f"model set {models.id})\n"
            f"- team {ep.begin.team_id}\n- {'compromised (truth)' if ep.compromised >= 0 else 'blamed'} agent: {blamed}\n"
            f"- team return {end.team_return:.3f}; " + ", ".join(f"{k} {v:.3f}" for k, v in end.metrics.items()) + "\n")


class Recorder:
    """Writes flagged episodes to ``folder``, at most ``per_minute`` recordings per minute.

    With ``background`` (the live detector's way) a writer *process* builds and saves the files: building a
    recording holds a GIL for milliseconds, which in a thread of the detector showed up in its latency. The
    counts of written and failed recordings come back as they finish; :meth:`close` waits for every accepted
    one. A recording that fails (disk full, permissions) is counted in ``failed`` with its last error.
    """

    def __init__(self, folder, per_minute: int = 60, background: bool = False):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.per_minute = per_minute
        self.written = self.skipped = self.failed = 0
        self.last_error = ""
        self._times: deque[float] = deque()
        self._jobs = self._results = self._process = None
        if background:
            ctx = multiprocessing.get_context("spawn")  # no fork of a process holding Zenoh and torch threads
            self._jobs, self._results = ctx.Queue(), ctx.Queue()
            self._process = ctx.Process(target=_writer_main, args=(self._jobs, self._results), daemon=True,
                                        name="marlguard-recorder")
            self._process.start()

    def record(self, ep, end, models, compromised: int = -1) -> Path | None:
        now = time.monotonic()
        while self._times and now - self._times[0] > 60.0:
            self._times.popleft()
        if len(self._times) >= self.per_minute:
            self.skipped += 1
            return None
        self._times.append(now)
        path = self.folder / recording_name(end.run, end.episode)
        if self._jobs is not None:
            self._jobs.put((path, ep, end, RecordingInfo.of(models), compromised))
            self.poll()
            return path
        return path if self._count(_write(path, ep, end, models, compromised)) else None

    def _count(self, error: str | None) -> bool:
        """Counts one finished recording (``error`` None: written); True when it was written."""
        if error is None:
            self.written += 1
            return True
        self.failed += 1
        self.last_error = error
        return False

    def poll(self) -> None:
        """Takes in the results of recordings finished in the background so far."""
        while self._results is not None:
            try:
                self._count(self._results.get_nowait())
            except queue.Empty:
                return

    def close(self) -> None:
        """Waits for the recordings accepted so far (background mode)."""
        if self._process is None:
            return
        self._jobs.put(None)
        self._process.join()
        self.poll()
        self._process = self._jobs = self._results = None


def _write(path, ep, end, models, compromised) -> str | None:
    """None when written, else the one-line error (one bad write must not stop the detector)."""
    try:
        write_recording(path, ep, end, models, compromised)
    except Exception as err:
        return f"{path}: {type(err).__name__}: {err}"
    return None


def _writer_main(jobs, results) -> None:
    """The background writer process: one recording per job until None."""
    while (job := jobs.get()) is not None:
        results.put(_write(*job))
