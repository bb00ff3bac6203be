"""Assembling episodes from the streams for the recorder: begin, steps, verdicts (and truth), end.

The recorder sees what any other subscriber sees: the generator's begin, steps and end (truth when asked)
and the detector's verdicts, all through one subscriber so an episode's own records keep their order. An
episode is *settled* when its end has come and every step it received has its verdict: the end usually
overtakes the last verdicts, which the detector sends after scoring the last micro-batch. One that is not
settled ``grace_s`` after its end (a step the detector rejected, a detector that died) is settled with what
it has. Which settled episodes are recorded is one rule, :func:`should_record`: by default those the
detector alarmed (its Alarm record, published before the verdicts of its micro-batch, so an episode with
every verdict in has its alarm in too); the rule ``flagged`` keeps the older "any flagged step".

A recording shows the steps that have both their record and their verdict, in step order: exactly the
steps the detector scored, so it holds what the detector itself would have drawn.

Inputs are a table from record type to handler (:meth:`EpisodeAssembler.inputs`); the detector's alarm is
the episode-level one (:attr:`AssembledEpisode.alarm`).

With ``full_lane`` (the names of the models the detector scores in its full lane, full_lane.py), the
detector's scores records are an input too: a step's scores are its verdict's and its full-lane scores, and an
episode is settled once every judged step has both. The full lane may lag behind the verdicts: an episode
with every verdict in waits ``full_lane_grace_s`` after its end for its scores, then is settled with what it
has; the models whose scores did not all come are left out of its recording
(:meth:`AssembledEpisode.complete_models`) and the episode is counted in ``late_scores``, not as incomplete.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from marlguard.streams.records import NO_AGENT, Alarm, Begin, End, Scores, Step, Truth, Verdict


@dataclass
class EpisodeContent:
    """What a recording draws of an episode (:mod:`.content` reads these fields; a live episode has them too)."""

    begin: Begin
    steps: list[Step]
    scores: list[dict[str, float]]  # one per step: every model's score
    flagged_at: list[int]  # steps whose verdict flagged
    blamed: list[int]  # the agent each flagged step's verdict attributed
    compromised: int = NO_AGENT  # from truth


@dataclass
class AssembledEpisode:
    begin: Begin
    steps: dict[int, Step] = field(default_factory=dict)  # t -> the first step record with that t
    verdicts: dict[int, Verdict] = field(default_factory=dict)  # t -> the first verdict on it
    end: End | None = None
    alarm: Alarm | None = None  # the detector's alarm on it (the first, if one were repeated)
    compromised: int = NO_AGENT  # from truth, when subscribed
    ended_at: float | None = None  # when its end arrived (monotonic seconds)
    received: int = 0  # its records so far
    full_lane: tuple[str, ...] = ()  # the models expected in scores records
    full: dict[int, dict[str, float]] = field(default_factory=dict)  # t -> the full lane's scores of step t

    @property
    def next_t(self) -> int:
        """Progress, under the name the episode watchdog reads: records received so far."""
        return self.received

    def judged(self) -> list[int]:
        """The steps with both their record and their verdict, in order."""
        return sorted(t for t in self.steps if t in self.verdicts)

    def settled(self) -> bool:
        return self.end is not None and self.all_judged() and not self.late_scores()

    def all_judged(self) -> bool:
        """Every step received has its verdict."""
        return all(t in self.verdicts for t in self.steps)

    def late_scores(self) -> int:
        """Judged steps still without every full-lane model's score."""
        return sum(len(self.full.get(t, ())) < len(self.full_lane) for t in self.judged()) if self.full_lane else 0

    def complete_models(self) -> set[str]:
        """The models with a score at every judged step (every verdict's; the full lane's that caught up)."""
        judged = self.judged()
        names = set.intersection(*(set(self.verdicts[t].scores) for t in judged)) if judged else set()
        return names | {n for n in self.full_lane if all(n in self.full.get(t, ()) for t in judged)}

    def missing(self) -> str:
        """What this ended episode lacks ("" when complete): steps never received, steps never judged."""
        lacks = []
        unseen = self.end.n_steps - len(self.steps) if self.end is not None else 0
        if unseen > 0:
            lacks.append(f"{unseen} of {self.end.n_steps} steps never arrived")
        unjudged = len(self.steps) - len(self.judged())
        if unjudged:
            lacks.append(f"{unjudged} steps without a verdict")
        return "; ".join(lacks)

    def content(self) -> EpisodeContent:
        steps = self.judged()
        flagged = [t for t in steps if self.verdicts[t].flag]
        return EpisodeContent(self.begin, [self.steps[t] for t in steps],
                              [{**self.verdicts[t].scores, **self.full.get(t, {})} for t in steps],
                              flagged, [int(self.verdicts[t].attributed) for t in flagged], self.compromised)


RULES = ("alarmed", "flagged")
"""Which episodes are recorded: ``alarmed`` (the default) those with an alarm, ``flagged`` those with a
flagged step in some verdict."""


def is_flagged(ep: AssembledEpisode) -> bool:
    """Some verdict of the episode flagged a step."""
    return any(v.flag for v in ep.verdicts.values())


def should_record(ep: AssembledEpisode, rule: str = "alarmed") -> bool:
    """The rule that picks the episodes to record (one of RULES): the detector alarmed the episode, or with
    ``flagged`` some verdict of it flagged a step."""
    if rule not in RULES:
        raise ValueError(f"unknown recording rule {rule!r}; known: {', '.join(RULES)}")
    return ep.alarm is not None if rule == "alarmed" else is_flagged(ep)


class EpisodeAssembler:
    """The episodes being assembled: ``open`` (begun, not ended) and those ended but not yet settled.

    ``model_set``: the id of the set whose verdicts are recorded; verdicts of any other set are counted in
    ``foreign`` and left out (the recording's thresholds are that set's). Records of no episode being
    assembled (never begun here, or arriving after it was settled) are counted in ``unmatched`` by kind.

    An ended episode waits for its last verdicts while a detector is alive (``detector_alive()``, the
    service's liveliness watch), up to ``max_wait_s`` after its end (a detector far behind); with no detector
    alive it is settled without them once no verdict of the set has arrived for ``grace_s`` since its end
    (before the set's first verdict a detector may still be starting: then only ``max_wait_s`` applies). A
    wall-clock grace from the end alone gave up on most episodes of a loaded detector that judged its backlog in
    batches of several seconds.
    """

    def __init__(self, model_set: str, grace_s: float = 5.0, max_wait_s: float = 60.0,
                 detector_alive=lambda: False, full_lane: tuple[str, ...] = (), full_lane_grace_s: float = 15.0):
        self.model_set, self.grace_s, self.max_wait_s = model_set, grace_s, max_wait_s
        self.detector_alive = detector_alive
        self.last_verdict_at = float("-inf")  # when the last verdict of the set arrived (any episode)
        self.full_lane, self.full_lane_grace_s = tuple(full_lane), full_lane_grace_s
        self.open: dict[tuple[str, int], AssembledEpisode] = {}
        self._ended: dict[tuple[str, int], AssembledEpisode] = {}
        self.seen = 0
        self.unmatched: Counter[str] = Counter()
        self.foreign: Counter[str] = Counter()
        self._handlers = self.inputs()

    def inputs(self) -> dict[type, object]:
        """Record type -> its handler: the inputs the recorder subscribes to."""
        out = {Begin: self._begin, Step: self._step, Verdict: self._verdict, Alarm: self._alarm, Truth: self._truth,
               End: self._end}
        return {**out, Scores: self._scores} if self.full_lane else out

    def add(self, rec, now: float) -> None:
        handler = self._handlers.get(type(rec))
        if handler is not None:
            handler(rec, now)

    def _find(self, rec, kind: str, ended_too: bool = False) -> AssembledEpisode | None:
        key = (rec.run, rec.episode)
        ep = self.open.get(key) or (self._ended.get(key) if ended_too else None)
        if ep is None:
            self.unmatched[kind] += 1
        else:
            ep.received += 1
        return ep

    def _begin(self, rec: Begin, now: float) -> None:
        key = (rec.run, rec.episode)
        if key in self.open or key in self._ended:
            self.unmatched["begin"] += 1  # a repeated begin: the first one stands
            return
        self.open[key] = AssembledEpisode(rec, full_lane=self.full_lane)
        self.seen += 1

    def _step(self, rec: Step, now: float) -> None:
        if (ep := self._find(rec, "step")) is not None:
            ep.steps.setdefault(rec.t, rec)

    def _verdict(self, rec: Verdict, now: float) -> None:
        if rec.model_set != self.model_set:
            self.foreign[rec.model_set] += 1
            return
        self.last_verdict_at = now
        if (ep := self._find(rec, "verdict", ended_too=True)) is not None:
            ep.verdicts.setdefault(rec.t, rec)

    def _alarm(self, rec: Alarm, now: float) -> None:
        if rec.model_set != self.model_set:
            self.foreign[rec.model_set] += 1
            return
        if (ep := self._find(rec, "alarm", ended_too=True)) is not None and ep.alarm is None:
            ep.alarm = rec

    def _scores(self, rec: Scores, now: float) -> None:
        """Each row's scores join its step (the first scores of a model on a step stand)."""
        if rec.model_set != self.model_set:
            self.foreign[rec.model_set] += 1
            return
        columns = {n: v.tolist() for n, v in rec.scores.items() if n in self.full_lane}
        for k, (episode, t) in enumerate(zip(rec.episode.tolist(), rec.t.tolist(), strict=True)):
            ep = self.open.get((rec.run, episode)) or self._ended.get((rec.run, episode))
            if ep is None:
                self.unmatched["scores"] += 1
                continue
            ep.received += 1
            got = ep.full.setdefault(t, {})
            for name, values in columns.items():
                got.setdefault(name, values[k])

    def _truth(self, rec: Truth, now: float) -> None:
        if (ep := self._find(rec, "truth", ended_too=True)) is not None:
            ep.compromised = rec.compromised

    def _end(self, rec: End, now: float) -> None:
        if (ep := self._find(rec, "end")) is not None:
            ep.end, ep.ended_at = rec, now
            self._ended[(rec.run, rec.episode)] = self.open.pop((rec.run, rec.episode))

    def settle(self, now: float, force: bool = False) -> list[AssembledEpisode]:
        """The ended episodes now settled (all of them with ``force``), taken out of the assembly."""
        done = [key for key, ep in self._ended.items() if force or ep.settled() or self._given_up(ep, now)]
        return [self._ended.pop(key) for key in done]

    def _given_up(self, ep: AssembledEpisode, now: float) -> bool:
        waited = now - ep.ended_at
        if waited >= self.max_wait_s:
            return True
        if ep.all_judged():  # only full-lane scores missing: they get their own grace
            return waited >= max(self.grace_s, self.full_lane_grace_s)
        started = self.last_verdict_at > float("-inf")  # before its first verdict the detector is starting up
        return started and not self.detector_alive() and now - max(ep.ended_at, self.last_verdict_at) >= self.grace_s

    def unsettled(self) -> int:
        """Ended episodes still waiting for verdicts."""
        return len(self._ended)

    def abandon(self, key: tuple[str, int]) -> AssembledEpisode | None:
        """Takes an open episode out (its end never came)."""
        return self.open.pop(key, None)
