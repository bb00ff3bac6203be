"""The outside account of a chaos soak: every step a generator's sent log names is judged, reported or lost.

An independent subscriber (its own session, on the router like everyone) takes every verdict and every
diagnostic. After the run each sent step (run, e, t) is put in the first class that holds:

    judged                 a verdict for (run, e, t) arrived
    reported:<reason>      a diagnostic named the step ("step t of run/e", any reason: no_begin, duplicate, ...)
    reported:gap           a later verdict of episode e arrived (its ``gap`` counts the step as missing)
    reported:<reason>      a diagnostic named episode e (incomplete, no_begin of its end, ...; or one of kind
                           unconfirmed: before_join, begin_gone, an episode a replacement worker left to the
                           worker it replaces, detector/live/recovery.py)
    reported:uncovered     its generator sent it while its shard had no live detector (and said so)
    reported:in_flight     its generator named episode e in flight when its shard's detector went away,
                           after it had sent the step
    lost                   none of these: a defect

Steps a killed generator never sent are in no sent log and counted nowhere. Each step's episode is placed
in the interval of faults it began in: interval i holds the episodes begun from ``LEAD_S`` before fault i
to ``LEAD_S`` before fault i + 1 (an episode begun just before a kill is that kill's); interval 0 those
before the first fault.
"""

from __future__ import annotations

import re
from collections import Counter

from marlguard.streams.records import Diagnostic, Verdict
from marlguard.tools.lab.chaos.cluster import RUN_PREFIX
from marlguard.tools.lab.chaos.sent_log import Sent

LEAD_S = 2.0
_NAMED = re.compile(r"(?:(?:step|truth) (\d+) of )?(" + RUN_PREFIX + r"[\w.-]+?)/(\d+)")


class Ledger:
    def __init__(self):
        self.verdicts: dict[tuple[str, int], int] = {}  # (run, e) -> bit t set when step t's verdict came
        self.duplicates = 0
        self.step_reason: dict[tuple[str, int, int], str] = {}
        self.episode_reason: dict[tuple[str, int], str] = {}
        self.diagnostics: Counter[str] = Counter()  # every diagnostic by reason (hostile payloads included)
        self.last: tuple[str, int, int] | None = None  # (run, e, t) of the latest verdict
        self.ignore: set[tuple[str, int, int]] = set()  # steps spoofed on purpose (hostile.py): their rejects
        self.recovered_at_close = 0  # the ``recovered`` count of detectors that closed (a kind "recovery"
        # diagnostic, where the detector publishes one: zenoh.ext recovery); read by name, absent = 0

    def take(self, rec) -> None:
        if isinstance(rec, Verdict):
            key, bit = (rec.run, rec.episode), 1 << rec.t
            seen = self.verdicts.get(key, 0)
            self.duplicates += bool(seen & bit)
            self.verdicts[key] = seen | bit
            self.last = (rec.run, rec.episode, rec.t)
        elif isinstance(rec, Diagnostic) and rec.kind in ("reject", "unconfirmed"):
            self.diagnostics[rec.reason] += 1
            for t, run, e in _NAMED.findall(rec.message)[:1]:
                if t:
                    if (run, int(e), int(t)) not in self.ignore:
                        self.step_reason.setdefault((run, int(e), int(t)), rec.reason)
                else:
                    self.episode_reason.setdefault((run, int(e)), rec.reason)
        elif isinstance(rec, Diagnostic) and rec.kind == "recovery" and rec.reason == "recovered":
            self.recovered_at_close += rec.count

    @property
    def judged(self) -> int:
        return sum(v.bit_count() for v in self.verdicts.values())

    def classify(self, sent: Sent, e: int, t: int) -> str:
        run = sent.run
        seen = self.verdicts.get((run, e), 0)
        if seen >> t & 1:
            return "judged"
        if (run, e, t) in self.step_reason:
            return "reported:" + self.step_reason[run, e, t]
        if seen >> (t + 1):  # a later step's verdict: its gap counts this one
            return "reported:gap"
        if (run, e) in self.episode_reason:
            return "reported:" + self.episode_reason[run, e]
        if (e, t) in sent.uncovered:
            return "reported:uncovered"
        if t < sent.in_flight.get(e, 0):  # steps go out in t order: the first n were sent before the note
            return "reported:in_flight"
        return "lost"

    def account(self, sents: list[Sent], fault_ns: list[int]) -> dict:
        """Counts by class over every sent log, overall and per fault interval, and the lost steps' episodes."""
        total: Counter[str] = Counter()
        per: list[Counter[str]] = [Counter() for _ in range(len(fault_ns) + 1)]
        lost_examples: list[str] = []
        logged: dict[tuple[str, int], int] = {}
        for sent in sents:
            for e, steps in sent.steps.items():
                interval = sum(f - LEAD_S * 1e9 <= sent.begun_ns.get(e, 0) for f in fault_ns)
                logged[sent.run, e] = sum(1 << t for t in steps)
                for t in steps:
                    cls = self.classify(sent, e, t)
                    total[cls] += 1
                    per[interval][cls] += 1
                    if cls == "lost" and len(lost_examples) < 20:
                        lost_examples.append(f"{sent.run}/{e} step {t}")
        unlogged = sum((bits & ~logged.get(key, 0)).bit_count() for key, bits in self.verdicts.items())
        return {"total": dict(total), "per_interval": [dict(c) for c in per], "lost_examples": lost_examples,
                "judged_unlogged": unlogged}
