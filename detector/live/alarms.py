"""Episode alarms, live: the model set's sequential detector (detector/models/sequential.py) run per episode.

For each open episode the service keeps S_t, the CUSUM over the clean-tail surprisal z_t of the set's
sequential base model's score of step t, updated as each step's verdict is scored, in step order:

    S_t = max(0, S_{t-1} + z_t - k),   S_{-1} = 0,   alarm at the first t with S_t > h,

with k and h the set's (``ModelSet.sequential``: h calibrated on clean validation episodes so that at most
``alpha`` of them ever alarm). The arithmetic is that of :func:`..models.sequential.cusum_paths`, row for
row, so `marlguard score` finds the same alarms offline (detector/offline/alarms.py). A missing step adds
nothing (its row is absent offline too). The statistic is per episode: the scores of every shipped base model
are per window, not per agent; the agent blamed is the one the set's primary attributes at the alarm step.
"""

from __future__ import annotations

import time

import numpy as np

from marlguard.detector.models.sequential import STATISTIC
from marlguard.detector.modelsets.model_set import ModelSet
from marlguard.streams.records import NO_AGENT, Alarm


class EpisodeAlarms:
    """Per episode its running statistic, and the one alarm of its first crossing (on the episode itself:
    ``cusum`` and ``alarm`` of each live episode)."""

    def __init__(self, models: ModelSet):
        self.sequential, self.model_set = models.sequential, models.id
        self.raised = 0

    @property
    def active(self) -> bool:
        """Whether the set has a sequential detector (a set without one raises no alarm)."""
        return self.sequential is not None

    def update(self, batch: list, scores: dict[str, np.ndarray], blamed: np.ndarray | None) -> list[Alarm]:
        """The alarms a micro-batch raises: ``batch`` rows (episode, step record, ...) in arrival order (an
        episode's steps in t order), ``scores`` every model's scores of them, ``blamed`` the primary's agent."""
        if self.sequential is None:
            return []
        seq = self.sequential
        z = seq.surprisal(scores[seq.base]).tolist()
        out = []
        for k, row in enumerate(batch):
            ep = row[0]
            if ep.alarm is not None:
                continue
            ep.cusum = s = max(0.0, ep.cusum + z[k] - seq.k)  # cusum_paths' arithmetic
            if s > seq.h:
                rec = row[1]
                agent = NO_AGENT if blamed is None else int(blamed[k])
                ep.alarm = Alarm(rec.run, rec.episode, rec.t, seq.base, STATISTIC, s, seq.h, agent, self.model_set,
                                 time.time_ns())
                out.append(ep.alarm)
        self.raised += len(out)
        return out
