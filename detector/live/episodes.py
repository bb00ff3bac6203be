"""What the live detector keeps per episode: its begin record, its window, and the steps it has seen.

Steps must come in order. A step after a gap is scored with the missing rows masked out and its verdict
carries ``gap`` = how many earlier steps never arrived (never silently bridged); a repeated step, a late
one, or a step of an episode that never began, is rejected with a reason.

An episode is bound to the source of its begin (streams/transport/source.py): its steps, end and truth
from any other source are rejected as ``spoofed`` and change nothing. A run is bound likewise while any of
its episodes is open, so an injected begin cannot take an episode id the run's generator has yet to begin
(a generator restarted under the same run id is accepted once the earlier episodes are closed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from marlguard.detector.features import EpisodeRows, feature_size
from marlguard.streams.errors import MarlguardError
from marlguard.streams.records import Alarm, Begin, Step


class StepRejected(MarlguardError):
    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass
class LiveEpisode:
    begin: Begin
    rows: EpisodeRows
    next_t: int = 0
    missing: int = 0  # steps that never arrived so far
    steps: list[Step] = field(default_factory=list)  # kept only while recordings are on
    scores: list[dict[str, float]] = field(default_factory=list)  # likewise, one per verdict
    flagged_at: list[int] = field(default_factory=list)
    blamed: list[int] = field(default_factory=list)  # attributed agent at each flagged step
    compromised: int = -1  # from truth, when the detector subscribes to it
    source: str | None = None  # who sent the begin; None: an anonymous publisher
    cusum: float | tuple | None = None  # the sequential detector's state so far (alarms.py; None: no step yet)
    alarm: Alarm | None = None  # its one alarm, once raised
    recovered: int = 0  # how its begin came (streams/transport/reach.py): 0 live, else history or recovery


class EpisodeTracker:
    """Per-episode windows for every open episode of one environment."""

    def __init__(self, spec, window: int, keep_steps: bool):
        self.spec, self.window, self.keep_steps = spec, window, keep_steps
        self.d = feature_size(spec)
        self.open: dict[tuple[str, int], LiveEpisode] = {}
        self._runs: dict[str, list] = {}  # run -> [source of its open episodes, how many are open]
        self._closed: dict[tuple[str, int], None] = {}  # the last 100,000 episodes closed: a recovered copy
        # of one of their begins (history or recovery) is a duplicate, not a new episode

    def begin(self, rec: Begin, source: str | None = None, recovered: int = 0) -> LiveEpisode:
        key = (rec.run, rec.episode)
        if recovered and key in self._closed:
            raise StepRejected("duplicate", f"recovered begin of {rec.run}/{rec.episode}, which ended here")
        bound = self._runs.get(rec.run)
        if bound is not None and bound[0] != source:
            raise StepRejected("spoofed", f"begin of {rec.run}/{rec.episode} from {_name(source)}, "
                                          f"not the source of the run's open episodes")
        if key in self.open:
            raise StepRejected("duplicate", f"begin of {rec.run}/{rec.episode} repeated")
        ep = LiveEpisode(rec, EpisodeRows(self.d, self.window), source=source, recovered=recovered)
        self.open[key] = ep
        if bound is None:
            self._runs[rec.run] = [source, 1]
        else:
            bound[1] += 1
        return ep

    def opened(self, what: str, run: str, episode: int, source: str | None) -> LiveEpisode:
        """The open episode a record of ``source`` belongs to; StepRejected when there is none
        (``no_begin``) or another source began it (``spoofed``)."""
        ep = self.open.get((run, episode))
        if ep is None or ep.source != source:
            _refuse(what, run, episode, source, ep)
        return ep

    def step(self, rec: Step, source: str | None = None) -> tuple[LiveEpisode, int]:
        """(episode, gap: steps of it missing so far) for a step; StepRejected for one that cannot be scored.
        Its window is read later, with :meth:`windows`, for the whole micro-batch at once."""
        ep = self.open.get((rec.run, rec.episode))
        if ep is None or ep.source != source:  # one comparison: the source was read once for its message
            _refuse(f"step {rec.t}", rec.run, rec.episode, source, ep)
        if rec.t == ep.next_t - 1:
            raise StepRejected("duplicate", f"step {rec.t} of {rec.run}/{rec.episode} arrived twice")
        if rec.t < ep.next_t:
            raise StepRejected("out_of_order", f"step {rec.t} of {rec.run}/{rec.episode} after step {ep.next_t - 1}")
        if rec.t >= ep.begin.episode_len:
            raise StepRejected("field", f"step {rec.t} of {rec.run}/{rec.episode} beyond its length {ep.begin.episode_len}")
        ep.missing += rec.t - ep.next_t  # the rows in between stay zero with mask 0
        ep.rows.put(rec.t, rec.float_block())  # = step_features(obs, actions): the wire's float block
        ep.next_t = rec.t + 1
        if self.keep_steps:
            ep.steps.append(rec)
        return ep, ep.missing

    def windows(self, steps: list[tuple[LiveEpisode, int]]) -> tuple[np.ndarray, np.ndarray]:
        """(x (B, W, D), mask (B, W)) of (episode, t) pairs, read from the episodes' rows in one gather."""
        views = [ep.rows.window_of(t) for ep, t in steps]
        return np.stack([v[0] for v in views]), np.stack([v[1] for v in views])

    def close(self, run: str, episode: int) -> LiveEpisode | None:
        ep = self.open.pop((run, episode), None)
        if ep is not None:
            self._closed[run, episode] = None
            if len(self._closed) > 100_000:
                del self._closed[next(iter(self._closed))]
            bound = self._runs[run]
            bound[1] -= 1
            if not bound[1]:
                del self._runs[run]
        return ep


def _refuse(what: str, run: str, episode: int, source: str | None, ep: LiveEpisode | None):
    """Raises the reason a record of ``source`` cannot join episode ``ep`` (None: not open)."""
    if ep is None:
        raise StepRejected("no_begin", f"{what} of {run}/{episode}, which never began")
    raise StepRejected("spoofed", f"{what} of {run}/{episode} from {_name(source)}, not the source of its begin")


def _name(source: str | None) -> str:
    return "an anonymous publisher" if source is None else f"source {source}"
