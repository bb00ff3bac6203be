"""The live detector's two lanes: which models judge the verdict, and a worker that scores all the others.

The **fast lane** is what a verdict needs: the set's primary (whose flag is the verdict's) and the model its
sequential statistic accumulates (episode alarms). The **full lane** is every other model of the set: each
micro-batch's windows are handed to :class:`FullLane`, a thread with its own queue, which scores them with
every full-lane model and publishes, per run and shard, scores records (kind 8, SCHEMA.md) of every step,
so the slowest model never delays a verdict.

Nothing is dropped: when the full lane falls behind, its queue grows (``lag``, in steps, shown on the status
line with its peak); past ``max_lag_steps`` the fast lane waits for it (``held``) rather than lose a step or
grow without bound. A lane that is behind scores the micro-batches waiting for it together, up to
``max_rows`` windows a call: most models cost less per window in larger batches, so the lane catches up
faster the further behind it is, while one that keeps up scores each micro-batch as it comes. A non-finite
score is clipped as the verdict's are (nonfinite.py) and counted on the status line. Each scores row is model m's ``score(x, mask)`` of the same window the verdict was
scored on, so it equals `marlguard score`'s of that model offline.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from marlguard.detector.live.nonfinite import clip_scores
from marlguard.streams.codec.message import MESSAGE_TARGET, encode_messages
from marlguard.streams.codec.scores import split_scores

logger = logging.getLogger(__name__)

LANES = ("fast", "full")
"""``fast``: the fast lane only (the other models are not scored); ``full``: both lanes."""


def lanes_of(models) -> tuple[list[str], list[str]]:
    """(fast, full) model names of a model set: fast = its primary, then its sequential statistic's base
    model when that is another one; full = the set's other models, in the set's order."""
    fast = [models.primary]
    if models.sequential is not None and models.sequential.base != models.primary:
        fast.append(models.sequential.base)
    return fast, [name for name in models.models if name not in fast]


def default_lanes(models) -> str:
    """``full`` when the set has a model beyond its fast lane, else ``fast`` (the two are then the same)."""
    return "full" if lanes_of(models)[1] else "fast"


def scored_lanes(models, lanes: str | None = None) -> tuple[list[str], list[str]]:
    """(fast, full) as a detector run with ``lanes`` scores them (None: :func:`default_lanes`): with "fast"
    the full lane is empty (its models are not scored at all)."""
    lanes = lanes or default_lanes(models)
    if lanes not in LANES:
        raise ValueError(f"unknown lanes {lanes!r}; known: {', '.join(LANES)}")
    fast, full = lanes_of(models)
    return fast, full if lanes == "full" else []


@dataclass
class Block:
    """One micro-batch handed to the full lane: the windows and who each row is."""

    x: np.ndarray
    mask: np.ndarray
    runs: list[str]
    episode: np.ndarray
    t: np.ndarray
    sent_ns: list


def block_of(batch: list, x: np.ndarray, mask: np.ndarray) -> Block:
    """The Block of a micro-batch of (episode, step, gap, sent_ns) entries and its windows."""
    return Block(x, mask, [b[1].run for b in batch], np.array([b[1].episode for b in batch], np.int64),
                 np.array([b[1].t for b in batch], np.int64), [b[3] for b in batch])


class FullLane:
    """Scores blocks with the full-lane models on a thread of its own and publishes their scores records.

    ``publisher_of(run)`` gives the run's RecordPublisher (its ``scores`` keys). ``lag`` counts the steps
    submitted and not yet published."""

    def __init__(self, models: dict, model_set: str, publisher_of, max_lag_steps: int = 500_000,
                 latency_window: int = 20_000, max_rows: int = 4096):
        self.models, self.model_set, self.publisher_of = models, model_set, publisher_of
        self.max_lag_steps, self.max_rows = max_lag_steps, max_rows
        self.lag = self.peak_lag = self.published = self.held = self.records = 0
        self.unscored = 0  # steps handed over after the lane failed: counted, not queued
        self.nonfinite = 0  # (step, model) scores that were NaN/inf, published clipped (nonfinite.py)
        self.latency_ms: collections.deque[float] = collections.deque(maxlen=latency_window)
        self.failed: str | None = None
        self._queue: collections.deque[Block] = collections.deque()
        self._cond = threading.Condition()
        self._stopping = False
        self._thread = threading.Thread(target=self._loop, name="full-lane", daemon=True)
        self._thread.start()

    # -- the fast lane's side ---------------------------------------------------------------------------
    def submit(self, block: Block) -> None:
        """Queues a micro-batch; waits while the lane lags ``max_lag_steps`` or more (never drops it)."""
        n = len(block.t)
        with self._cond:
            if self.failed is not None:
                self.unscored += n
                return
            if self.lag + n > self.max_lag_steps and self.lag:
                self.held += 1
                while self.lag + n > self.max_lag_steps and self.lag and self.failed is None:
                    self._cond.wait(0.1)
            self._queue.append(block)
            self.lag += n
            self.peak_lag = max(self.peak_lag, self.lag)
            self._cond.notify_all()

    def drain(self, timeout_s: float = 60.0) -> bool:
        """Waits until every submitted step is published (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.lag and self.failed is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
        return self.failed is None

    def close(self, timeout_s: float = 60.0) -> None:
        """Publishes what is queued (up to ``timeout_s``), then stops the thread."""
        if not self.drain(timeout_s):
            logger.warning("full lane: %d steps still unscored at close (%s)", self.lag,
                           self.failed or f"not done in {timeout_s:g} s")
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self._thread.join(timeout=5.0)

    def take_peak_lag(self) -> int:
        peak, self.peak_lag = max(self.peak_lag, self.lag), self.lag
        return peak

    def line(self) -> str:
        """Its part of the status line: lag (peak since the last line), steps published, latency."""
        part = f"full lane ({len(self.models)} models) lag {self.lag} steps (peak {self.take_peak_lag()})"
        part += f", {self.published} steps scored"
        if self.latency_ms:
            arr = np.fromiter(self.latency_ms, float)
            part += f", latency p50 {np.percentile(arr, 50):.1f} ms p99 {np.percentile(arr, 99):.1f} ms"
        if self.held:
            part += f", verdicts held {self.held} times at its lag limit"
        if self.nonfinite:
            part += f", {self.nonfinite} non-finite scores clipped"
        if self.failed:
            part += f", FAILED: {self.failed}; {self.unscored} steps since left unscored"
        return part

    # -- the lane's thread ------------------------------------------------------------------------------
    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._stopping:
                    self._cond.wait()
                if not self._queue:
                    return
                block = self._take()
            try:
                self._score(block)
            except Exception as err:  # the verdicts go on; the status line says the full lane stopped
                logger.exception("full lane failed")
                with self._cond:
                    self.failed = f"{type(err).__name__}: {err}"[:200]
                    self._cond.notify_all()
                return
            with self._cond:
                self.lag -= len(block.t)
                self._cond.notify_all()

    def _take(self) -> Block:
        """The next micro-batch, joined with those queued behind it up to ``max_rows`` windows (under the lock)."""
        blocks = [self._queue.popleft()]
        rows = len(blocks[0].t)
        while self._queue and rows + len(self._queue[0].t) <= self.max_rows:
            blocks.append(self._queue.popleft())
            rows += len(blocks[-1].t)
        if len(blocks) == 1:
            return blocks[0]
        return Block(np.concatenate([b.x for b in blocks]), np.concatenate([b.mask for b in blocks]),
                     [r for b in blocks for r in b.runs], np.concatenate([b.episode for b in blocks]),
                     np.concatenate([b.t for b in blocks]), [s for b in blocks for s in b.sent_ns])

    def _score(self, block: Block) -> None:
        scores, bad = clip_scores({name: m.score(block.x, block.mask) for name, m in self.models.items()})
        self.nonfinite += sum(len(rows) for rows in bad.values())
        now = time.time_ns()
        runs = np.asarray(block.runs, dtype=object)
        for run in dict.fromkeys(block.runs):
            rows = np.flatnonzero(runs == run) if len(set(block.runs)) > 1 else np.arange(len(block.t))
            self._publish(run, block.episode[rows], block.t[rows], {n: s[rows] for n, s in scores.items()}, now)
        done = time.time_ns()
        self.latency_ms.extend((done - s) / 1e6 for s in block.sent_ns if s is not None)
        self.published += len(block.t)

    def _publish(self, run: str, episode: np.ndarray, t: np.ndarray, scores: dict, now: int) -> None:
        pub = self.publisher_of(run)
        shards = episode % pub.n_shards
        for shard in np.unique(shards).tolist():
            rows = np.flatnonzero(shards == shard)
            records = split_scores(run, self.model_set, episode[rows], t[rows], {n: s[rows] for n, s in scores.items()},
                                   now, MESSAGE_TARGET)
            for payload in encode_messages(records):
                pub.publish_bytes(int(episode[rows[0]]), "scores", payload)
            self.records += len(records)
