"""What the live detector keeps per episode: its begin record, its window, and the steps it has seen.

Steps must come in order. A step after a gap is scored with the missing rows masked out and its verdict
carries ``gap`` = how many earlier steps never arrived (never silently bridged); a repeated step, a late
one, or a step of an episode that never began, is rejected with a reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from marlguard.detector.features import EpisodeRows, feature_size
from marlguard.streams.errors import MarlguardError
from marlguard.streams.records import Begin, Step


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


class EpisodeTracker:
    """Per-episode windows for every open episode of one environment."""

    def __init__(self, spec, window: int, keep_steps: bool):
        self.spec, self.window, self.keep_steps = spec, window, keep_steps
        self.d = feature_size(spec)
        self.open: dict[tuple[str, int], LiveEpisode] = {}

    def begin(self, rec: Begin) -> LiveEpisode:
        key = (rec.run, rec.episode)
        if key in self.open:
            raise StepRejected("duplicate", f"begin of {rec.run}/{rec.episode} repeated")
        ep = LiveEpisode(rec, EpisodeRows(self.d, self.window))
        self.open[key] = ep
        return ep

    def step(self, rec: Step) -> tuple[LiveEpisode, int]:
        """(episode, gap: steps of it missing so far) for a step; StepRejected for one that cannot be scored.
        Its window is read later, with :meth:`windows`, for the whole micro-batch at once."""
        ep = self.open.get((rec.run, rec.episode))
        if ep is None:
            raise StepRejected("no_begin", f"step {rec.t} of {rec.run}/{rec.episode}, which never began")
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
        return self.open.pop((run, episode), None)
