"""What a recording of a flagged episode holds, logged into one Rerun recording stream.

One timeline ``step`` = the episode step (no wall-clock timeline, no start-time property, so the data are
reproducible; the recording id is unique per file, so two files of one episode never merge in the viewer).
What never changes over the episode (colours, radii, labels, series names, the map's landmarks and trails,
the summary) is logged once as static data; only what changes per step is a column on ``step``:

- ``map/landmarks`` (the target marked), ``map/trails/<agent>`` trajectories, ``map/agents`` positions per
  step with static colours and labels, the blamed (or, with truth, the compromised) agent drawn in red;
- ``scores/<model>`` per step with ``scores/<model>/threshold``;
- ``actions/<agent>``: the five components of every agent's executed action per step;
- ``log``: one event per flagged step; ``episode``: a markdown summary for humans (why, first flag, model set);
- the recording property ``episode`` (:class:`.properties.EpisodeProperties`) for programs, and a name;
- a *default* blueprint laying out map, scores, actions and log: the viewer uses it unless the user has a
  layout of their own (``save(path, default_blueprint=...)``, never ``send_blueprint(make_active=True)``).
"""

from __future__ import annotations

import functools
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from marlguard.detector.recording.properties import PROPERTY, EpisodeProperties
from marlguard.streams.envspec import ACTION_NAMES, env_spec

APPLICATION_ID = "marlguard"  # stable: every marlguard recording is one application in the viewer
RED, BLUE, GREY, GOLD = [230, 60, 60], [70, 130, 230], [150, 150, 150], [240, 190, 40]
RADIUS = 0.05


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


@functools.cache
def default_blueprint() -> rrb.Blueprint:
    """The layout every recording suggests (built once: it is the same for all)."""
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial2DView(origin="map", name="map"),
        rrb.Vertical(rrb.TimeSeriesView(origin="scores", name="scores"), rrb.TimeSeriesView(origin="actions", name="actions"),
                     rrb.Horizontal(rrb.TextLogView(origin="log", name="flags"), rrb.TextDocumentView(origin="episode"))),
        column_shares=[1, 1]))


def save_episode(tmp: Path, ep, end, models: RecordingInfo, compromised: int) -> None:
    """Logs the episode (see the module's docstring for what) into a recording saved at ``tmp``.

    ``ep``: an :class:`.assembly.EpisodeContent`, or anything with its fields (begin, steps, scores per step,
    flagged steps, blamed agents, compromised)."""
    spec = env_spec(models.env)
    blamed = compromised if compromised >= 0 else most_blamed(ep)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(str(tmp), default_blueprint=default_blueprint())
    try:  # a failure halfway still closes the file, which the caller then discards
        t = np.array([s.t for s in ep.steps])
        idx = [rr.TimeColumn("step", sequence=t)]
        _log_map(rec, ep, spec, blamed, idx)
        _log_scores(rec, ep, models, idx)
        _log_actions(rec, ep, spec, idx)
        _log_flags(rec, ep, models, t)
        _log_summary(rec, ep, end, models, blamed, compromised)
        rec.flush()
    finally:
        rec.disconnect()


def _log_summary(rec, ep, end, models: RecordingInfo, blamed: int, compromised: int) -> None:
    """The recording's name and properties (for programs) and the markdown document (for humans)."""
    rec.send_recording_name(f"episode {end.run}/{end.episode}")
    rec.send_property(PROPERTY, rr.AnyValues(**properties(ep, end, models, blamed, compromised).as_values()))
    rec.log("episode", rr.TextDocument(summary_markdown(ep, end, models, blamed), media_type="text/markdown"),
            static=True)


def _log_map(rec, ep, spec, blamed: int, idx) -> None:
    """Agents (positions per step, styling once), landmarks with the target, and each agent's trail."""
    steps = ep.steps
    pos = np.stack([s.agent_pos for s in steps])  # (T, N, 2)
    colors = np.array([RED if i == blamed else BLUE for i in range(spec.n_agents)], np.uint8)
    rec.log("map/agents", rr.Points2D.from_fields(colors=colors, radii=RADIUS, labels=list(spec.agents)), static=True)
    rec.send_columns("map/agents", indexes=idx, columns=rr.Points2D.columns(
        positions=pos.reshape(-1, 2)).partition([spec.n_agents] * len(steps)))
    lm, target = steps[0].landmark_pos, steps[0].target
    rec.log("map/landmarks", rr.Points2D(lm, radii=RADIUS, colors=[GOLD if k == target else GREY for k in range(len(lm))],
                                         labels=["target" if k == target else f"landmark {k}" for k in range(len(lm))]),
            static=True)
    for i, name in enumerate(spec.agents):
        rec.log(f"map/trails/{name}", rr.LineStrips2D([pos[:, i]], colors=[colors[i]]), static=True)


def _log_scores(rec, ep, models: RecordingInfo, idx) -> None:
    for name, threshold in models.thresholds.items():
        values = np.array([s[name] for s in ep.scores])
        rec.log(f"scores/{name}", rr.SeriesLines(names=[name]), static=True)
        rec.send_columns(f"scores/{name}", indexes=idx, columns=rr.Scalars.columns(scalars=values))
        rec.log(f"scores/{name}/threshold", rr.SeriesLines(colors=[GREY], names=["threshold"]), static=True)
        rec.send_columns(f"scores/{name}/threshold", indexes=idx,
                         columns=rr.Scalars.columns(scalars=np.full(len(values), threshold)))


def _log_actions(rec, ep, spec, idx) -> None:
    actions = np.stack([s.actions for s in ep.steps])  # (T, N, 5)
    for i, name in enumerate(spec.agents):
        rec.log(f"actions/{name}", rr.SeriesLines(names=list(ACTION_NAMES)), static=True)
        rec.send_columns(f"actions/{name}", indexes=idx, columns=rr.Scalars.columns(scalars=actions[:, i]))


def _log_flags(rec, ep, models: RecordingInfo, t: np.ndarray) -> None:
    primary, threshold = models.primary, models.thresholds[models.primary]
    steps = np.asarray(ep.flagged_at, np.int64)
    scores = [ep.scores[int(np.flatnonzero(t == step)[0])][primary] for step in ep.flagged_at]
    messages = [f"step {step}: flagged by {primary} (score {score:.4g} > threshold {threshold:.4g})"
                for step, score in zip(ep.flagged_at, scores, strict=True)]
    rec.send_columns("log", indexes=[rr.TimeColumn("step", sequence=steps)],
                     columns=rr.TextLog.columns(text=messages, level=["WARN"] * len(messages)))


def most_blamed(ep) -> int:
    """The agent the detector blamed most often at flagged steps (-1 if it never named one)."""
    named = [b for b in ep.blamed if b >= 0]
    return int(np.bincount(named).argmax()) if named else -1


def properties(ep, end, models: RecordingInfo, blamed: int, compromised: int) -> EpisodeProperties:
    names = tuple(models.thresholds)
    return EpisodeProperties(
        run=end.run, episode=int(end.episode), env=models.env, team_id=ep.begin.team_id, steps=len(ep.steps),
        model_set=models.id, primary=models.primary, models=names,
        thresholds=tuple(float(models.thresholds[n]) for n in names),
        max_scores=tuple(float(max(s[n] for s in ep.scores)) for n in names),
        flagged_steps=tuple(int(s) for s in ep.flagged_at), blamed=int(blamed), compromised=int(compromised),
        team_return=float(end.team_return))


def summary_markdown(ep, end, models: RecordingInfo, blamed: int) -> str:
    first = f", first at step {ep.flagged_at[0]}" if ep.flagged_at else ""  # an alarm needs no flagged step
    return (f"# episode {end.run}/{end.episode}\n\n"
            f"- flagged at {len(ep.flagged_at)} of {len(ep.steps)} steps{first}\n"
            f"- flagged by: {models.primary} (threshold {models.thresholds[models.primary]:.4g}, "
            f"model set {models.id})\n"
            f"- team {ep.begin.team_id}\n- {'compromised (truth)' if ep.compromised >= 0 else 'blamed'} agent: {blamed}\n"
            f"- team return {end.team_return:.3f}; " + ", ".join(f"{k} {v:.3f}" for k, v in end.metrics.items()) + "\n")
