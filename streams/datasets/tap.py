"""Recording a live stream into a dataset: episodes are assembled from their records, then written.

An episode is written once its begin, end, every step 0..n_steps-1 and (with truth) every truth label
have arrived. What cannot be written is never dropped silently: :meth:`Tap.finish` writes the complete
part of unfinished episodes, lists them as incomplete in the metadata, and returns a report of what was
missing; duplicates, steps of episodes that never began and records of another team, environment or
execution mode are counted as rejects (the dataset's execution mode is its first begin's: a version-1 begin,
which names none, counts as soft), and so are records of an episode whose id does not fit an int64 and ends that carry
metrics the environment has no column for (DATASET.md).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from marlguard.streams.datasets.dataset import EXECUTION_KEY
from marlguard.streams.datasets.schema import ENV_METRICS, INT64_MAX, EpisodeInfo
from marlguard.streams.datasets.writer import DatasetWriter
from marlguard.streams.records import Begin, End, Record, Step, Truth, execution_of
from marlguard.streams.seeds import range_of


@dataclass
class _Episode:
    begin: Begin | None = None
    end: End | None = None
    steps: dict[int, Step] = field(default_factory=dict)
    truths: dict[int, Truth] = field(default_factory=dict)


@dataclass
class TapReport:
    written_episodes: int = 0
    incomplete_episodes: int = 0
    rows: int = 0
    unwritten_steps: int = 0  # steps of incomplete episodes that lacked their truth
    not_recorded: int = 0  # episodes still in flight when the episode limit was reached
    rejects: Counter = field(default_factory=Counter)
    ignored: Counter = field(default_factory=Counter)  # verdicts and diagnostics: not dataset content

    def lines(self) -> list[str]:
        out = [f"{self.written_episodes} complete episodes, {self.incomplete_episodes} incomplete, {self.rows} rows"]
        if self.unwritten_steps:
            out.append(f"{self.unwritten_steps} steps of incomplete episodes not written (no truth label)")
        if self.not_recorded:
            out.append(f"{self.not_recorded} episodes in flight after the episode limit not recorded")
        if self.rejects:
            out.append("rejected: " + ", ".join(f"{k} {v}" for k, v in sorted(self.rejects.items())))
        if self.ignored:
            out.append("ignored (not dataset records): " + ", ".join(f"{k} {v}" for k, v in sorted(self.ignored.items())))
        return out


class Tap:
    """Feeds records in with :meth:`add`; complete episodes go to the dataset as soon as they are whole."""

    def __init__(self, path, env: str, with_truth: bool = True):
        self.path, self.env, self.with_truth = path, env, with_truth
        self.report = TapReport()
        self.team_id: str | None = None
        self.execution: str | None = None  # the first begin's (execution_of), the dataset's metadata
        self._open: dict[tuple[str, int], _Episode] = {}
        self._done: set[tuple[str, int]] = set()
        self._writer: DatasetWriter | None = None

    @property
    def complete(self) -> int:
        return self.report.written_episodes

    def add(self, record: Record) -> None:
        kind = type(record).__name__.lower()
        if kind in ("verdict", "alarm", "scores", "diagnostic"):  # what detectors and components publish
            self.report.ignored[kind] += 1
            return
        if isinstance(record, Truth) and not self.with_truth:
            self.report.ignored["truth"] += 1
            return
        problem = self._problem(record)
        if problem:
            self.report.rejects[problem] += 1
            return
        key = (record.run, record.episode)
        if key in self._done:
            self.report.rejects["duplicate"] += 1
            return
        ep = self._open.setdefault(key, _Episode())
        if not self._place(ep, record):
            self.report.rejects["duplicate"] += 1
            return
        if self._is_whole(ep):
            self._write(key, ep, complete=True)

    def _problem(self, record: Record) -> str | None:
        if getattr(record, "env", self.env) != self.env:
            return "env_mismatch"
        if record.episode > INT64_MAX:
            return "episode_id_range"
        if isinstance(record, End) and not set(record.metrics) <= set(ENV_METRICS[self.env]):
            return "unknown_metrics"
        return None

    def _place(self, ep: _Episode, record: Record) -> bool:
        if isinstance(record, Begin):
            if ep.begin is not None:
                return False
            if self.team_id is None:
                self.team_id, self.execution = record.team_id, execution_of(record)
            ep.begin = record
        elif isinstance(record, End):
            if ep.end is not None:
                return False
            ep.end = record
        else:
            slot = ep.steps if isinstance(record, Step) else ep.truths
            if record.t in slot:
                return False
            slot[record.t] = record
        return True

    def _is_whole(self, ep: _Episode) -> bool:
        if ep.begin is None or ep.end is None:
            return False
        n = ep.end.n_steps
        if len(ep.steps) != n or (self.with_truth and len(ep.truths) != n):
            return False
        return all(t in ep.steps for t in range(n))

    def _write(self, key, ep: _Episode, complete: bool) -> None:
        mismatch = self._mismatch(ep.begin)
        if mismatch:
            self.report.rejects[mismatch] += 1 + len(ep.steps)
            del self._open[key]
            return
        writer = self._writer_for(ep.begin)
        for t in sorted(ep.steps):
            truth = ep.truths.get(t)
            if self.with_truth and truth is None:
                self.report.unwritten_steps += 1
                continue
            writer.add(ep.steps[t], truth)
            self.report.rows += 1
        writer.add_episode(EpisodeInfo.from_records(ep.begin, ep.end if complete else None))
        if complete:
            self.report.written_episodes += 1
        else:
            self.report.incomplete_episodes += 1
        del self._open[key]
        self._done.add(key)

    def _mismatch(self, begin: Begin) -> str | None:
        """Why an episode of ``begin`` does not belong in this dataset (another team or execution mode)."""
        if begin.team_id != self.team_id:
            return "team_mismatch"
        if execution_of(begin) != self.execution:
            return "execution_mismatch"
        return None

    def _writer_for(self, begin: Begin) -> DatasetWriter:
        if self._writer is None:
            seeds = range_of(begin.seed)
            self._writer = DatasetWriter(self.path, self.env, begin.team_id, seeds.name if seeds else "unknown",
                                         has_truth=self.with_truth,
                                         extra={"created_by": "marlguard tap", EXECUTION_KEY: self.execution})
        return self._writer

    def finish(self, keep_incomplete: bool = True) -> TapReport:
        """Closes the dataset (if anything was written).

        Unfinished episodes are written and listed as incomplete, or with ``keep_incomplete`` False
        (the recording stopped at its episode limit) left out and counted in ``report.not_recorded``.
        """
        for key, ep in list(self._open.items()):
            if not keep_incomplete:
                self.report.not_recorded += 1
                del self._open[key]
                continue
            if ep.begin is None:  # steps of an episode that never began: nothing to file them under
                self.report.rejects["no_begin"] += len(ep.steps) + len(ep.truths) + (ep.end is not None)
                del self._open[key]
                continue
            self._write(key, ep, complete=False)
        if self._writer is not None:
            self._writer.close()
        return self.report

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.abort()
