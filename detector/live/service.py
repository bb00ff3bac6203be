"""The live detector: subscribe to owned shards, window every step, score in micro-batches, publish verdicts.

Loop: take records as they come; steps join a micro-batch (the windows of all concurrent episodes) that is
scored when it is full or when no record is waiting, then one Verdict per step is published on the step's
verdict key. Nothing is dropped silently: malformed payloads and unusable steps are counted by reason and
reported on the diagnostics key; a step after missing ones carries the gap in its verdict; a model's
non-finite score is clipped and reported as ``nonfinite_score:<model>`` (nonfinite.py), never a stop. Records of an
episode from a source other than its begin's are rejected as ``spoofed`` (episodes.py) and change nothing.
A begin is read for its execution mode: one that names another mode than the model set was fitted on is
rejected ``execution_mismatch``, a version-1 begin (no mode) where the set is not soft ``execution_unknown``
(streams.records.execution_problem); that episode's later records are then ``no_begin``.

Recovery (recovery.py): the subscription is zenoh.ext's advanced one (streams/transport/advanced.py), so a
worker that starts late gets the open episodes' begins from the generator's cache and messages lost across
a router restart are fetched again; a step that comes before its episode's begin waits for it a moment
(parking.py); what is recovered is counted, what is lost for good is reported as before.

Episode alarms: the model set's sequential detector runs over the scored steps (alarms.py); an episode's
first crossing is published as an Alarm on the episode's alarm key, before the verdicts of its micro-batch
(so a reader that has every verdict of an episode has its alarm too). Verdicts, flags included, are unchanged.

Two lanes (full_lane.py): a verdict carries the fast lane's scores (the set's primary, and the model of its
sequential statistic); with ``lanes`` "full" (the default when the set has other models) every other model
scores the same windows on a thread of its own and its scores go out as scores records on the step's
scores key, every step, lagging rather than dropping when that thread falls behind. With ``full_lane``
"process" this service scores none of them: a score-lane process beside it does (score_lane.py).

Online learning (online.py, with ``learn_dir``): the set's ``learns_online`` models leave the full lane for an
online lane of their own, which scores each episode at its end, teaches it to them when it was judged normal,
and checkpoints them to ``learn_dir`` (detector/modelsets/online.py has the rule and its order). With
``allow_execution_mismatch`` a begin of the other execution mode is accepted instead of rejected, and every
verdict of that episode carries the named value ``execution_mismatch`` = 1 (SCHEMA.md, verdict).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from marlguard.detector.live.alarms import EpisodeAlarms
from marlguard.detector.live.episodes import EpisodeTracker, StepRejected
from marlguard.detector.live.full_lane import FullLane, block_of, scored_lanes
from marlguard.detector.live.nonfinite import guard_batch
from marlguard.detector.live.online import OnlineLane
from marlguard.detector.live.parking import OrphanPark
from marlguard.detector.live.recovery import RecoveryCounts, closed_before_join, refused, report_recovery
from marlguard.detector.live.stats import LiveStats
from marlguard.detector.live.trace import trace_from_env
from marlguard.detector.live.watchdog import EpisodeWatchdog, reap_abandoned, report_open_at_exit
from marlguard.detector.modelsets.model_set import ModelSet
from marlguard.detector.modelsets.online import LearnConfig, learning_models
from marlguard.streams.codec.verdicts import encode_verdict_frames
from marlguard.streams.envspec import env_spec
from marlguard.streams.errors import UsageError
from marlguard.streams.records import MISMATCH, Begin, End, Step, Truth, execution_problem
from marlguard.streams.transport import alive, keys
from marlguard.streams.transport.advanced import RECOVERY, RecoverySettings
from marlguard.streams.transport.publish import KIND_OF, RecordPublisher
from marlguard.streams.transport.reach import HISTORY
from marlguard.streams.transport.subscribe import RecordSubscriber

logger = logging.getLogger(__name__)

@dataclass
class ServiceConfig:
    env: str = "spread"
    worker: int = 0
    n_workers: int = 1
    n_shards: int = 1
    instance: str = "w0"
    batch: int = 2048  # most windows scored together
    max_wait_ms: float = 2.0  # longest a step waits for its micro-batch to fill
    # how long the loop waits for one more message before scoring a micro-batch that is not full; 0: scores as soon
    # as no message is queued; env MARLGUARD_IDLE_WAIT_MS sets it (both measured: detector/RESULTS.md, two lanes)
    idle_wait_ms: float = dataclasses.field(default_factory=lambda: float(os.environ.get("MARLGUARD_IDLE_WAIT_MS", 0.3)))
    status_every_s: float = 5.0
    truth: bool = False  # also subscribe to truth and keep live precision / recall
    keep_steps: bool = False  # keep each episode's steps and scores (recordings are `marlguard record`'s job)
    episode_timeout_s: float = 30.0  # an open episode without a step for this long is closed as incomplete
    lanes: str | None = None  # "fast" (the verdict's models only) or "full" (all); None: full_lane.default_lanes
    full_lane_max_lag: int = 500_000  # steps the full lane may lag before the fast lane waits (~1.1 KB each, spread)
    full_lane: str = "thread"  # "thread": scored here; "process": by a score-lane process beside it (score_lane.py)
    learn_dir: str | None = None  # online learning: checkpoints here (resumed from); None: the models stay frozen
    learn: LearnConfig = dataclasses.field(default_factory=LearnConfig)  # which episodes teach, how often to save
    allow_execution_mismatch: bool = False  # score episodes of the other execution mode (marked in verdicts)
    recovery: RecoverySettings = RECOVERY  # zenoh.ext history and recovery (PLAIN: gaps are only reported)
    hold_orphans_s: float = 1.0  # how long a step waits for its episode's begin (an end for its last steps)
    history_steps: bool = False  # judge cached steps sent before this detector started (False: a replacement
    # worker judges from its start on, with the gap reported, instead of judging again what the worker it replaces
    # judged; begins and ends are taken from history either way)


class DetectorService:
    def __init__(self, session: zenoh.Session, models: ModelSet, cfg: ServiceConfig, out=None):
        # ``out``: where status lines go (default: this module's logger, at INFO)
        self.session, self.models, self.cfg = session, models, cfg
        self.out = out or logger.info
        self.spec = env_spec(cfg.env)
        if models.env != cfg.env:
            raise ValueError(f"model set {models.id} is for {models.env}, not {cfg.env}")
        kinds = {"begin", "step", "end"} | ({"truth"} if cfg.truth else set())
        # One subscriber per shard over every kind: an episode's begin, steps and end must arrive in the
        # order they were sent, and Zenoh orders only what one subscriber receives.
        if cfg.n_workers == 1:
            exprs = [keys.env_keyexpr(cfg.env)]
        else:
            exprs = keys.worker_keyexprs(cfg.env, cfg.worker, cfg.n_workers, cfg.n_shards)
        self.tracker = EpisodeTracker(self.spec, models.window, keep_steps=cfg.keep_steps)
        self._pubs: dict[str, RecordPublisher] = {}
        self.stats = LiveStats(with_truth=cfg.truth)
        self.alarms = EpisodeAlarms(models)
        fast, full = scored_lanes(models, cfg.lanes)
        self.fast = dataclasses.replace(models, models={n: models.models[n] for n in fast})  # the verdict's
        self._warm_up()
        self.online = self._online_lane(fast)
        full = [n for n in full if self.online is None or n not in self.online.models]
        self.full = None
        if full and cfg.full_lane == "thread":
            self.full = FullLane({n: models.models[n] for n in full}, models.id, self._pubs.__getitem__,
                                 cfg.full_lane_max_lag)
        if not self.alarms.active:
            logger.warning("model set %s has no sequential detector: no episode alarms", models.id)
        self.warned_teams: set[str] = set()
        self.mismatched: set[tuple[str, int]] = set()  # open episodes scored despite their execution mode
        # REMOTE: the subscription covers this detector's own verdict keys; they need not loop back into it.
        self.recovery = RecoveryCounts()
        self.park = OrphanPark(cfg.hold_orphans_s if cfg.recovery.enabled else 0.0)
        self.sub = RecordSubscriber(session, exprs, "detector", cfg.instance, kinds=kinds,
                                    allowed_origin=zenoh.Locality.REMOTE, recovery=cfg.recovery)
        shards = keys.shards_of_worker(cfg.worker, cfg.n_workers, cfg.n_shards)
        self.token = self._announce(shards)
        self._pending: list = []
        self._ending: list = []  # end records waiting for their episode's last verdicts
        self.watchdog = EpisodeWatchdog(session, cfg.episode_timeout_s)
        self.trace = trace_from_env()  # MARLGUARD_TRACE: per-step timestamps for the latency bench (trace.py)

    def _warm_up(self) -> None:
        """Scores one blank window with the verdict's models before this detector subscribes or declares its
        liveliness: a model's first call builds what it builds lazily (the likelihood's onnxruntime session,
        about a second), which would otherwise hold back the first steps' verdicts by as long."""
        w = self.models.window
        self.fast.score_all(np.zeros((1, w, self.tracker.d), np.float32), np.ones((1, w), bool))

    def _announce(self, shards: list[int]):
        """The liveliness token that says this service is subscribed (a detector's: generators wait for it)."""
        return alive.declare_detector(self.session, self.cfg.instance, self.cfg.env, self.cfg.n_shards, shards)

    def _online_lane(self, fast: list[str]) -> OnlineLane | None:
        if self.cfg.learn_dir is None:
            return None
        learning = learning_models(self.models.models)
        in_fast = [n for n in learning if n in fast]
        if in_fast:
            raise UsageError(f"{', '.join(in_fast)} judges the verdicts of model set {self.models.id}: online "
                             f"learning is for models outside the fast lane")
        return OnlineLane(learning, self.models.id, self.cfg.learn_dir, self.cfg.learn, self._pubs.__getitem__)

    # -- records ----------------------------------------------------------------------------------------
    def handle(self, got, hold: bool = True) -> None:
        """One record; ``hold``: one of an episode not begun may wait for its begin (parking.py)."""
        rec = got.record
        if got.recovered == HISTORY and not self.cfg.history_steps and isinstance(rec, Step):
            self.recovery.stale += 1  # the previous worker's (recovery.py)
            return
        try:
            if isinstance(rec, Step):
                ep, gap = self.tracker.step(rec, got.source)
                self._pending.append((ep, rec, gap, got.sent_ns))
            elif isinstance(rec, Begin):
                self._begin(rec, got.source, got.recovered)
            elif isinstance(rec, End):
                self._end(rec, got.key, got.source, got.recovered)
            elif isinstance(rec, Truth):
                self._truth(rec, got.source)
        except StepRejected as err:
            refused(self, got, err, hold)
        else:
            if got.recovered:
                self.recovery.recovered[KIND_OF[type(rec)]] += 1

    def _truth(self, rec: Truth, source: str | None) -> None:
        """Live precision / recall; a label of an open episode counts only from the source of its begin."""
        ep = self.tracker.open.get((rec.run, rec.episode))
        if ep is not None:
            self.tracker.opened(f"truth {rec.t}", rec.run, rec.episode, source)
            ep.compromised = rec.compromised
        self.stats.truth(rec)

    def _begin(self, rec: Begin, source: str | None, recovered: int = 0) -> None:
        problem = execution_problem(rec, self.models.execution)
        allowed = problem is not None and self.cfg.allow_execution_mismatch and problem[0] == "execution_mismatch"
        if problem is not None and not allowed:
            self.park.refuse((rec.run, rec.episode))
            raise StepRejected(*problem)
        if rec.team_id != self.models.team_id and rec.team_id not in self.warned_teams:
            self.warned_teams.add(rec.team_id)
            logger.warning("episodes of team %s but model set %s was made for team %s; verdicts may be unreliable",
                           rec.team_id[:12], self.models.id, self.models.team_id[:12])
        self.tracker.begin(rec, source, recovered)
        if problem is not None:
            self.mismatched.add((rec.run, rec.episode))
        if rec.run not in self._pubs:
            scores = self.full is not None or self.online is not None
            kinds = keys.DETECTOR_KINDS if scores else ("verdict", "alarm")
            self._pubs[rec.run] = RecordPublisher(self.session, self.cfg.env, rec.run, rec.n_shards, kinds=kinds)
        for held in self.park.claim((rec.run, rec.episode)):  # its steps that came first, in their order
            self.recovery.held += 1
            self.handle(held, hold=False)

    def _end(self, rec: End, key: str, source: str | None, recovered: int = 0) -> None:
        """Queues the end: it is closed after the next flush, so the episode's last verdicts go out first
        and a burst of ends does not break the micro-batch into small pieces."""
        self.tracker.opened("end", rec.run, rec.episode, source)
        self._ending.append((rec, key))
        if recovered:
            self.recovery.ends[rec.run, rec.episode] = recovered

    def _close(self, rec: End, key: str) -> None:
        if self._tail_may_come(rec) and self.park.defer_end(rec, key):
            return  # its last steps may still come through recovery (parking.py)
        ep = self.tracker.close(rec.run, rec.episode)
        if ep is None:  # a second end queued before the first one closed the episode
            self.sub.reject("duplicate", key, f"end of {rec.run}/{rec.episode} repeated")
            return
        if closed_before_join(self, ep, self.recovery.ends.pop((rec.run, rec.episode), 0)):
            return
        missing = ep.missing + max(0, rec.n_steps - ep.next_t)
        if missing:
            self.stats.incomplete += 1
            self.sub.reject("incomplete", key, f"episode {rec.run}/{rec.episode} ended with {missing} of {rec.n_steps} steps missing")
        self.stats.episodes += 1
        self.mismatched.discard((rec.run, rec.episode))
        if self.online is not None:
            self.online.end(ep, complete=not missing)
        if ep.flagged_at:
            self.stats.flagged_episodes += 1
        if ep.alarm is not None:
            self.stats.alarmed_episodes += 1

    def _tail_may_come(self, rec: End) -> bool:
        """Whether steps at the tail of ``rec``'s open episode are missing and may still come after its end."""
        ep = self.tracker.open.get((rec.run, rec.episode))
        if ep is None or ep.next_t >= rec.n_steps:
            return False
        return self.cfg.history_steps or self.recovery.ends.get((rec.run, rec.episode)) != HISTORY

    # -- scoring ----------------------------------------------------------------------------------------
    def flush(self) -> None:
        self._ending += self.park.ends_due(lambda r: not self._tail_may_come(r))
        if self._pending:
            self._score(self._pending)
            self._pending = []
        ending, self._ending = self._ending, []
        for rec, key in ending:
            self._close(rec, key)

    def _score(self, batch: list) -> None:
        scoring = time.time_ns() if self.trace is not None else 0
        x, mask = self.tracker.windows([(b[0], b[1].t) for b in batch])
        scores, blamed = self.fast.score_all(x, mask)
        scores = guard_batch(self.sub, self.cfg.env, batch, scores)  # NaN/inf: clipped, reported (nonfinite.py)
        flags = self.models.flags(scores)[self.models.primary]
        attributed = np.where(flags, -1 if blamed is None else blamed, -1)
        self._remember(batch, scores, flags, attributed)
        if self.online is not None:
            self.online.keep(batch, x, mask)
        for alarm in self.alarms.update(batch, scores, blamed):
            self._pubs[alarm.run].publish(alarm)
        scored = time.time_ns() if self.trace is not None else 0
        self._publish_verdicts(batch, scores, flags, attributed)
        if self.trace is not None:
            self.trace.scored(batch, scoring, scored)
        self.stats.verdicts([b[1] for b in batch], flags, [b[3] for b in batch])
        if self.full is not None:  # after the verdicts are out: the full lane never delays them
            self.full.submit(block_of(batch, x, mask))

    def _remember(self, batch: list, scores: dict, flags: np.ndarray, attributed: np.ndarray) -> None:
        """What each episode keeps of its verdicts: flagged steps and whom they blamed; every score with
        ``keep_steps``."""
        for k in np.flatnonzero(flags).tolist():
            ep, rec = batch[k][0], batch[k][1]
            ep.flagged_at.append(rec.t)
            ep.blamed.append(int(attributed[k]))
        if self.tracker.keep_steps:
            columns = {n: v.tolist() for n, v in scores.items()}
            for k, b in enumerate(batch):
                b[0].scores.append({n: c[k] for n, c in columns.items()})

    def _publish_verdicts(self, batch: list, scores: dict, flags: np.ndarray, attributed: np.ndarray) -> None:
        """One verdict per step, sent as many-frame messages per run (frames built column-wise)."""
        rows_of: dict[tuple[str, bool], list[int]] = {}
        for k, b in enumerate(batch):
            rows_of.setdefault((b[1].run, (b[1].run, b[1].episode) in self.mismatched), []).append(k)
        for (run, mismatched), rows in rows_of.items():
            idx = np.asarray(rows)
            episodes = np.array([batch[k][1].episode for k in rows], np.int64)
            named = {n: v[idx] for n, v in scores.items()}
            if mismatched:  # scored despite its begin's execution mode: said in every verdict
                named[MISMATCH] = np.ones(len(rows))
            frames = encode_verdict_frames(run, episodes, [batch[k][1].t for k in rows], named, flags[idx],
                                           self.models.id, [batch[k][2] for k in rows], attributed[idx])
            self._pubs[run].publish_frames("verdict", frames, episodes)

    # -- the loop ---------------------------------------------------------------------------------------
    def run(self, should_stop=lambda: False, idle_exit_s: float | None = None) -> None:
        """Handles records until ``should_stop``; a micro-batch is scored when it is full, when no record
        is waiting (after ``idle_wait_ms``, 0.3 ms by default), or when its oldest step has waited ``max_wait_ms``
        (records that keep coming while a batch is open join it, but never for long; those that arrive while
        one is scored make the next one, so a busy loop batches by itself)."""
        last_status = last_data = last_reap = time.monotonic()
        oldest = None  # when the oldest step of the current micro-batch arrived
        max_wait, idle = self.cfg.max_wait_ms / 1e3, self.cfg.idle_wait_ms / 1e3
        while not should_stop():
            busy = self._pending or self._ending
            wait = min(idle, max(1e-4, oldest + max_wait - time.monotonic())) if oldest is not None else idle
            got = self.sub.get_batch(timeout_s=wait if busy else 0.1)
            now = time.monotonic()
            if got:
                last_data = now
                self._take(got)
                oldest = (oldest or now) if self._pending else None
            if (self._pending or self._ending) and (not got or (oldest is not None and now - oldest >= max_wait)):
                self.flush()
                oldest = None
            if now - last_reap >= 0.5:  # abandoned episodes: generator gone or silent (watchdog.py)
                for held in self.park.expired():  # their begin never came: reported as before
                    self.handle(held, hold=False)
                reap_abandoned(self)
                last_reap = now
            if now - last_status >= self.cfg.status_every_s:
                self.out(self.status_line())
                last_status = now
            if idle_exit_s is not None and not got and now - last_data > idle_exit_s:
                break
        self.flush()

    def _take(self, got: list) -> None:
        if self.trace is not None:
            self.trace.took(got)
        for one in got:
            self.handle(one)
            if len(self._pending) >= self.cfg.batch:
                self.flush()

    def status_line(self) -> str:
        line = self.stats.line(len(self.tracker.open), self.sub.rejects, self.sub.pending(),
                               self.sub.take_peak_pending())
        line = line if not self.recovery.line() else f"{line} | {self.recovery.line()}"
        line = line if self.full is None else f"{line} | {self.full.line()}"
        return line if self.online is None else f"{line} | {self.online.line()}"

    def close(self) -> None:
        for held in self.park.drain():
            self.handle(held, hold=False)
        self._ending += self.park.drain_ends()
        self.flush()
        report_recovery(self)
        if self.full is not None:
            self.full.close()  # its last scores out before the publishers go
        report_open_at_exit(self)
        if self.online is not None:
            self.online.close()  # the episodes closed above included, then the last checkpoint
        for pub in self._pubs.values():
            pub.close()
        self.sub.close()
        self.watchdog.close()
        self.token.undeclare()
        if self.trace is not None:
            self.trace.close()
