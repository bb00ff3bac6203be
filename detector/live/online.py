"""Online learning in the live detector: the set's ``learns_online`` models score and learn at episode end.

The rule is detector/modelsets/online.py's: per shard, in the order the service closes episodes, each ended
episode is scored by every learning model as it is, then taught to it when the episode was judged normal
(complete, no episode alarm, no flagged verdict; with gate "own" also none of the model's own scores over its
threshold). This lane owns those models (they leave the full lane): the service hands it each scored
micro-batch's windows (:meth:`OnlineLane.keep`, on the service's thread) and each closed episode
(:meth:`OnlineLane.end`); a thread of its own scores, learns and publishes the episode's scores records
(kind 8, on the step's scores key) at the episode's end, so a verdict never waits for learning and an
episode's online scores are those of one model state, which the offline replay reproduces
(detector/offline/online_replay.py). Checkpoints go to ``learn_dir`` every ``checkpoint_every`` episodes and
at close; a detector started with the same ``learn_dir`` resumes from its checkpoint.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marlguard.detector.modelsets.online import LearnConfig, OnlineLearning
from marlguard.streams.codec.message import MESSAGE_TARGET, encode_messages
from marlguard.streams.codec.scores import split_scores

logger = logging.getLogger(__name__)


@dataclass
class _Ended:
    run: str
    episode: int
    shard: int
    t: np.ndarray
    x: np.ndarray
    mask: np.ndarray
    judged_normal: bool


class OnlineLane:
    """The learning models of a live detector, on a thread: episode ends in, scores records out."""

    def __init__(self, models: dict, model_set: str, learn_dir, cfg: LearnConfig, publisher_of):
        self.learning = OnlineLearning(models, model_set, cfg)
        self.learn_dir = Path(learn_dir)
        self.resumed = self.learning.resume(self.learn_dir)
        self.model_set, self.publisher_of = model_set, publisher_of
        self.models = list(self.learning.base)
        self._rows: dict[tuple[str, int], list] = {}  # open episode -> [(t, x, mask) per scored block]
        self._queue: queue.Queue[_Ended | None] = queue.Queue()
        self.taught = self.scored = 0
        self.failed: str | None = None
        self._thread = threading.Thread(target=self._loop, name="online-lane", daemon=True)
        self._thread.start()

    # -- the service's side ---------------------------------------------------------------------------
    def keep(self, batch: list, x: np.ndarray, mask: np.ndarray) -> None:
        """Keeps each row's window with its episode until the episode ends (``batch`` rows: episode, step, ...)."""
        keys = [(b[1].run, b[1].episode) for b in batch]
        rows_of: dict[tuple[str, int], list[int]] = {}
        for k, key in enumerate(keys):
            rows_of.setdefault(key, []).append(k)
        for key, rows in rows_of.items():
            idx = np.asarray(rows)
            self._rows.setdefault(key, []).append((np.array([batch[k][1].t for k in rows], np.int64), x[idx], mask[idx]))

    def end(self, ep, complete: bool) -> None:
        """Queues a closed episode (a LiveEpisode): judged normal when complete, unalarmed and unflagged."""
        parts = self._rows.pop((ep.begin.run, ep.begin.episode), [])
        if not parts:
            return  # no step of it was scored: nothing to score or learn
        t = np.concatenate([p[0] for p in parts])
        x, mask = np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts])
        normal = complete and ep.alarm is None and not ep.flagged_at
        shard = ep.begin.episode % ep.begin.n_shards
        self._queue.put(_Ended(ep.begin.run, ep.begin.episode, shard, t, x, mask, normal))

    def close(self, timeout_s: float = 60.0) -> None:
        """Scores and learns what is queued, writes the last checkpoint, stops the thread."""
        self._queue.put(None)
        self._thread.join(timeout=timeout_s)
        if self._thread.is_alive():
            logger.warning("online lane: not done in %g s; no checkpoint at close", timeout_s)
            return
        if self.failed is None and self.learning.shards:
            self.learning.save(self.learn_dir)

    def line(self) -> str:
        part = (f"online lane ({len(self.models)} models) {self.scored} episodes scored, {self.taught} taught, "
                f"{self._queue.qsize()} queued")
        return part + (f", FAILED: {self.failed}" if self.failed else "")

    # -- the lane's thread ----------------------------------------------------------------------------
    def _loop(self) -> None:
        while (job := self._queue.get()) is not None:
            if self.failed is not None:
                continue
            try:
                self._one(job)
            except Exception as err:  # verdicts go on; the status line says the online lane stopped
                logger.exception("online lane failed")
                self.failed = f"{type(err).__name__}: {err}"[:200]

    def _one(self, job: _Ended) -> None:
        out = self.learning.end(job.shard, job.x, job.mask, job.judged_normal)
        self.scored += 1
        self.taught += any(out.taught.values())
        pub = self.publisher_of(job.run)
        episode = np.full(len(job.t), job.episode, np.int64)
        records = split_scores(job.run, self.model_set, episode, job.t, out.scores, time.time_ns(), MESSAGE_TARGET)
        for payload in encode_messages(records):
            pub.publish_bytes(job.episode, "scores", payload)
        if self.learning.due():
            self.learning.save(self.learn_dir)
