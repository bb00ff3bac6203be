"""What `marlguard demo` counts from the live stream: per run (one attack a run), the steps judged, the episodes
with an override (truth), the episodes the detector alarmed and how many steps after the first override, and
the per-step precision and recall against truth. It reads only records on Zenoh (verdicts, alarms, truth), as
an operator's dashboard would; the attack of each run is known because the demo started the run.
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from dataclasses import dataclass, field

from marlguard.streams.records import Alarm, Truth, Verdict


@dataclass(frozen=True)
class DemoRun:
    """One generator of the demo: its attack, setting and requested rate; ``run`` names its stream."""

    run: str
    attack: str
    setting: str = "white"
    rate: float = 0.0

    @property
    def label(self) -> str:
        return "clean" if self.attack == "none" else f"{self.attack} {self.setting}-box {self.rate:.0%}"


@dataclass
class RunTally:
    episodes: set = field(default_factory=set)
    first_override: dict = field(default_factory=dict)  # episode -> first overridden step
    alarms: dict = field(default_factory=dict)  # episode -> alarm step
    flags: dict = field(default_factory=dict)  # (episode, t) -> flagged
    labels: dict = field(default_factory=dict)  # (episode, t) -> overridden


class DemoTally:
    """Feed it every record (``add``); ``lines()`` is the summary the demo prints."""

    def __init__(self, runs: list[DemoRun]):
        self.runs = {r.run: r for r in runs}
        self.by_run: dict[str, RunTally] = defaultdict(RunTally)
        self.verdicts = 0

    def add(self, rec) -> None:
        tally = self.by_run[rec.run]
        if isinstance(rec, Verdict):
            self.verdicts += 1
            tally.episodes.add(rec.episode)
            tally.flags[(rec.episode, rec.t)] = rec.flag
        elif isinstance(rec, Truth):
            tally.labels[(rec.episode, rec.t)] = rec.overridden
            if rec.overridden:
                first = tally.first_override.get(rec.episode)
                tally.first_override[rec.episode] = rec.t if first is None else min(first, rec.t)
        elif isinstance(rec, Alarm):
            tally.alarms.setdefault(rec.episode, rec.t)

    def row(self, run: DemoRun) -> str:
        """One run's episode-level line: alarmed / attacked episodes, false alarms, median delay."""
        t = self.by_run[run.run]
        attacked = set(t.first_override)
        caught = [e for e in attacked if e in t.alarms and t.alarms[e] >= t.first_override[e]]
        false = [e for e in t.alarms if e not in attacked or t.alarms[e] < t.first_override[e]]
        delays = [t.alarms[e] - t.first_override[e] for e in caught]
        if run.attack == "none":
            return f"{run.label:32s} {len(t.episodes):4d} episodes, {len(t.alarms)} alarmed (false alarms)"
        share = f"{len(caught) / len(attacked):.0%}" if attacked else "-"
        delay = f", median delay {statistics.median(delays):g} steps" if delays else ""
        return (f"{run.label:32s} {len(t.episodes):4d} episodes, {len(attacked)} with an override, {len(caught)} "
                f"alarmed ({share}){delay}; {len(false)} alarmed before any override")

    def per_step(self) -> tuple[float, float]:
        """(precision, recall) of the per-step flags against truth, over every run."""
        tp = fp = fn = 0
        for t in self.by_run.values():
            for key, flag in t.flags.items():
                label = t.labels.get(key)
                if label is None:
                    continue
                tp, fp, fn = tp + (flag and label), fp + (flag and not label), fn + (label and not flag)
        nan = float("nan")
        return (tp / (tp + fp) if tp + fp else nan, tp / (tp + fn) if tp + fn else nan)

    def lines(self) -> list[str]:
        prec, rec = self.per_step()
        return ([self.row(r) for r in self.runs.values()]
                + [f"per-step flags against truth: precision {prec:.1%}, recall {rec:.1%}"])
