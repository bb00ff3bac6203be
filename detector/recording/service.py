"""The recorder service (`marlguard record`): Rerun recordings of alarmed episodes, out of the detector's path.

A process of its own that subscribes, like any other reader, to the episodes of the shards it covers
(begin, steps, end; truth with ``truth``) and to the detector's verdicts and alarms on them (and, with
``full_lane``, to its scores records: one more series per full-lane model in a recording); it assembles each
episode (:mod:`.assembly`), and when the episode is settled and :func:`.assembly.should_record` picks it
(``rule``: alarmed by default, or any flagged step), writes its
recording (:mod:`.recorder`: whole or not at all, a per-minute cap, a disk budget). Nothing passes from the
detector to it but what the detector publishes anyway: a recorder that falls behind, fails or dies changes
no verdict.

Episodes whose end never comes are closed as incomplete as the detector closes them (the generator's
liveliness token went, or no record for ``episode_timeout_s``: :class:`..live.watchdog.EpisodeWatchdog`);
ended episodes that lack steps or verdicts are counted incomplete too, and still recorded if flagged, with
the steps that were judged. On stop it takes in everything queued (however far behind it is), waits up to
``drain_s`` more for the verdicts of episodes already ended, settles them, and counts those still open as
incomplete.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace

import zenoh

from marlguard.detector.live.watchdog import EpisodeWatchdog
from marlguard.detector.recording.assembly import (
    RULES,
    AssembledEpisode,
    EpisodeAssembler,
    is_flagged,
    should_record,
)
from marlguard.detector.recording.recorder import MB, Recorder, RecordingInfo
from marlguard.streams.transport import alive, keys
from marlguard.streams.transport.publish import KIND_OF
from marlguard.streams.transport.subscribe import RecordSubscriber

logger = logging.getLogger(__name__)

COMPONENT = "recorder"  # on liveliness (alive/recorder/<instance>) and diagnostics keys


@dataclass
class RecorderConfig:
    folder: str = "recordings"
    env: str = "spread"
    worker: int = 0  # the shards covered: those of detector worker ``worker`` of ``n_workers``
    n_workers: int = 1
    n_shards: int = 1
    instance: str = "r0"
    truth: bool = False  # subscribe to truth: the compromised agent is marked in the recordings
    per_minute: int = 60  # most recordings started in any minute
    max_disk_mb: float | None = 1000.0  # the disk budget of the folder's recordings; None: no budget
    status_every_s: float = 5.0
    verdict_grace_s: float = 5.0  # after an episode's end, how long the detector may be silent before its
    # last verdicts are given up (assembly.EpisodeAssembler)
    verdict_max_wait_s: float = 60.0  # after an episode's end, the longest wait for its last verdicts
    episode_timeout_s: float = 30.0  # an open episode without a record for this long is closed as incomplete
    drain_s: float = 2.0  # on stop: the longest wait for the verdicts of episodes already ended
    rule: str = "alarmed"  # which episodes are recorded (assembly.RULES): alarmed ones, or any flagged step
    full_lane: tuple[str, ...] = ()  # the models the detector publishes in scores records (its full lane)
    full_lane_grace_s: float = 15.0  # after an episode's end, how long its full-lane scores may take


class DetectorWatch:
    """Whether some detector of ``env`` holds its liveliness token now (a liveliness subscriber with history,
    so tokens declared before the recorder started count too)."""

    def __init__(self, session: zenoh.Session, env: str):
        self.env = env
        self._alive: set[str] = set()
        self._sub = session.liveliness().declare_subscriber(keys.ALIVE_DETECTORS, self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        parsed = keys.parse_detector_alive(key)
        if not parsed or parsed[0] != self.env:
            return
        if sample.kind == zenoh.SampleKind.DELETE:
            self._alive.discard(key)
        else:
            self._alive.add(key)

    def any_alive(self) -> bool:
        return bool(self._alive)

    def close(self) -> None:
        self._sub.undeclare()


class RecorderService:
    def __init__(self, session: zenoh.Session, info: RecordingInfo, cfg: RecorderConfig, out=None):
        # ``out``: where status lines go (default: this module's logger, at INFO)
        self.session, self.info, self.cfg = session, info, cfg
        self.out = out or logger.info
        if info.env != cfg.env:
            raise ValueError(f"model set {info.id} is for {info.env}, not {cfg.env}")
        max_bytes = None if cfg.max_disk_mb is None else int(cfg.max_disk_mb * MB)
        self.recorder = Recorder(cfg.folder, cfg.per_minute, max_bytes)
        self.detectors = DetectorWatch(session, cfg.env)
        self.assembler = EpisodeAssembler(info.id, cfg.verdict_grace_s, cfg.verdict_max_wait_s, self.detectors.any_alive,
                                          cfg.full_lane, cfg.full_lane_grace_s)
        if cfg.rule not in RULES:
            raise ValueError(f"unknown recording rule {cfg.rule!r}; known: {', '.join(RULES)}")
        self.flagged = self.alarmed = self.incomplete = self.late_scores = 0
        kinds = {KIND_OF[t] for t in self.assembler.inputs()} - (set() if cfg.truth else {"truth"})
        # One subscriber per shard over every kind, as the detector's: an episode's records stay in order.
        if cfg.n_workers == 1:
            exprs = [keys.env_keyexpr(cfg.env)]
        else:
            exprs = keys.worker_keyexprs(cfg.env, cfg.worker, cfg.n_workers, cfg.n_shards)
        self.sub = RecordSubscriber(session, exprs, COMPONENT, cfg.instance, kinds=kinds)
        self.watchdog = EpisodeWatchdog(session, cfg.episode_timeout_s)
        self.token = alive.declare_component(session, COMPONENT, cfg.instance)  # last: subscribed, so ready

    # -- the loop ---------------------------------------------------------------------------------------
    def run(self, should_stop=lambda: False) -> None:
        """Takes in records until ``should_stop``; then drains (see the module's docstring)."""
        last_status = last_reap = time.monotonic()
        while not should_stop():
            now = self._take(self.sub.get_batch(timeout_s=0.1))
            if now - last_reap >= 0.5:
                self._reap()
                last_reap = now
            if now - last_status >= self.cfg.status_every_s:
                self.out(self.status_line())
                last_status = now
        self.drain()

    def _take(self, got) -> float:
        """Adds records to the assembly and finishes the episodes they settle; returns the time."""
        now = time.monotonic()
        for one in got:
            self.assembler.add(one.record, now)
        for ep in self.assembler.settle(now):
            self._finish(ep)
        return now

    def _finish(self, ep: AssembledEpisode) -> None:
        lacks = ep.missing()
        if lacks:
            self.incomplete += 1
            logger.debug("episode %s/%s incomplete: %s", ep.begin.run, ep.begin.episode, lacks)
        self.late_scores += ep.late_scores() > 0
        self.flagged += is_flagged(ep)
        self.alarmed += ep.alarm is not None
        if should_record(ep, self.cfg.rule):
            info = self.info
            if ep.full_lane:  # a model whose full-lane scores did not all come in time is left out, not half drawn
                complete = ep.complete_models()
                info = replace(info, thresholds={n: v for n, v in info.thresholds.items() if n in complete})
            self.recorder.record(ep.content(), ep.end, info, ep.compromised)

    def _reap(self) -> None:
        """Closes the open episodes whose end will not come (the watchdog's rule, as in the detector)."""
        for key, cause in self.watchdog.due(self.assembler.open, self.sub.oldest_pending_ns()):
            if self.assembler.abandon(key) is not None:
                self.incomplete += 1
                logger.debug("episode %s/%s closed incomplete: %s", *key, cause)

    def drain(self) -> None:
        """Takes in what is queued, waits up to ``drain_s`` for the last verdicts of ended episodes, settles
        every ended episode and counts the open ones incomplete."""
        deadline = time.monotonic() + self.cfg.drain_s
        while True:  # what is queued is taken in whole (a recorder behind its stream); only waiting is bounded
            got = self.sub.get_batch(timeout_s=0.05)
            now = self._take(got)
            if not got and (not self.assembler.unsettled() or now >= deadline):
                break
        for ep in self.assembler.settle(time.monotonic(), force=True):
            self._finish(ep)
        for key in list(self.assembler.open):
            self.assembler.abandon(key)
            self.incomplete += 1

    # -- reports ----------------------------------------------------------------------------------------
    def status_line(self) -> str:
        a = self.assembler
        line = (f"episodes {a.seen} seen, {len(a.open) + a.unsettled()} open, {self.alarmed} alarmed, "
                f"{self.flagged} flagged, "
                f"{self.incomplete} incomplete | {self.recorder.line()}")
        if self.late_scores:
            line += f" | {self.late_scores} settled before all their full-lane scores came"
        if self.sub.rejects:
            line += " | rejected " + ", ".join(f"{r} {n}" for r, n in sorted(self.sub.rejects.items()))
        if a.foreign:
            line += " | verdicts of other model sets " + ", ".join(f"{m} {n}" for m, n in sorted(a.foreign.items()))
        return line

    def summary(self) -> str:
        """The exit summary: every episode seen is accounted for."""
        r = self.recorder
        line = (f"{self.assembler.seen} episodes seen, {self.alarmed} alarmed, {self.flagged} flagged, recording "
                f"{self.cfg.rule} ones: {r.written} recordings written, "
                f"{r.skipped} skipped over the per-minute cap, {r.over_budget} over the disk budget, "
                f"{r.failed} failed, {self.incomplete} incomplete episodes; recordings in {self.cfg.folder}")
        if self.late_scores:
            line += (f"; {self.late_scores} episodes settled before all their full-lane scores came (those models "
                     f"left out of their recordings)")
        if r.budget_reached:
            line += f"; the disk budget of {r.max_bytes / MB:g} MB was reached: writing stopped"
        if r.failed:
            line += f"; last failure: {r.last_error}"
        return line

    def close(self) -> None:
        self.sub.close()
        self.watchdog.close()
        self.detectors.close()
        self.token.undeclare()
