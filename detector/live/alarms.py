"""Episode alarms, live: the model set's sequential detector (detector/models/sequential.py) run per episode.

For each open episode the service keeps the detector's state, updated as each step's verdict is scored, in
step order. The per-window CUSUM keeps S_t over the clean-tail surprisal z_t of the set's sequential base
model's score of step t; the per-agent CUSUM (detector/models/agent_sequential.py) keeps one S_i,t per
monitored agent over the base's per-agent scores:

    S_t = max(0, S_{t-1} + z_t - k)          alarm at the first t with S_t > h
    S_i,t = max(0, S_i,t-1 + z_i,t - k)      alarm at the first t with max_i S_i,t > h,

with S_{-1} = 0 and k and h the set's (``ModelSet.sequential``: h calibrated on clean validation episodes
so that at most ``alpha`` of them ever alarm). Each step is the detector's own ``advance``, the code
:func:`..models.sequential.crossings` runs row for row, so `marlguard score` finds the same alarms offline
(detector/offline/alarms.py). A missing step adds nothing (its row is absent offline too). The agent blamed
is the one whose statistic crossed (per agent), else the one the set's primary attributes at the alarm step.
"""

from __future__ import annotations

import time

import numpy as np

from marlguard.detector.models.agent_sequential import sequential_input
from marlguard.detector.modelsets.model_set import ModelSet
from marlguard.streams.records import NO_AGENT, Alarm


class EpisodeAlarms:
    """Per episode its running statistic, and the one alarm of its first crossing (on the episode itself:
    ``cusum``, the detector's state, None before its first step, and ``alarm`` of each live episode)."""

    def __init__(self, models: ModelSet):
        self.sequential, self.model_set = models.sequential, models.id
        self.raised = 0

    @property
    def active(self) -> bool:
        """Whether the set has a sequential detector (a set without one raises no alarm)."""
        return self.sequential is not None

    def update(self, batch: list, scores: dict[str, np.ndarray], blamed: np.ndarray | None) -> list[Alarm]:
        """The alarms a micro-batch raises: ``batch`` rows (episode, step record, ...) in arrival order (an
        episode's steps in t order), ``scores`` every model's scores of them (with ``agents`` for a per-agent
        detector: model_set.Scores), ``blamed`` the primary's agent."""
        if self.sequential is None:
            return []
        seq = self.sequential
        z = sequential_input(seq, scores)
        out = []
        for k, row in enumerate(batch):
            ep = row[0]
            if ep.alarm is not None:
                continue
            ep.cusum = state = seq.advance(seq.start() if ep.cusum is None else ep.cusum, z[k])
            value = seq.value(state)
            if value > seq.h:
                rec = row[1]
                agent = seq.crossing_agent(state)
                if agent is None:
                    agent = NO_AGENT if blamed is None else int(blamed[k])
                ep.alarm = Alarm(rec.run, rec.episode, rec.t, seq.base, seq.statistic, value, seq.h, agent,
                                 self.model_set, time.time_ns())
                out.append(ep.alarm)
        self.raised += len(out)
        return out
