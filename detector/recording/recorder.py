"""Writing Rerun recordings of episodes: one ``.rrd`` per episode, whole or not at all, within limits.

What a recording holds is :mod:`.content`; which episodes are recorded, and where their data come from, is
the recorder service (:mod:`.service`, `marlguard record`). Here: the file (a temporary name, then rename,
so a reader never sees half a recording) and the two limits that keep a disk safe: a cap on recordings per
minute and a disk budget. Every episode that is not written is counted under its reason, never silently.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path

from marlguard.detector.recording.content import RecordingInfo, save_episode
from marlguard.streams.artifacts import atomic_path
from marlguard.streams.errors import MarlguardError

__all__ = ["OverBudget", "Recorder", "RecordingInfo", "recording_name", "write_recording"]

MB = 1_000_000


class OverBudget(MarlguardError):
    """A recording larger than the room left under the disk budget (nothing was written)."""

    def __init__(self, path: Path, size: int, room: int):
        super().__init__(f"{path}: a recording of {size} bytes, {max(room, 0)} bytes left under the disk budget")
        self.size = size


def recording_name(run: str, episode: int) -> str:
    return f"episode-{run}-{episode}.rrd"


def write_recording(path: Path, ep, end, models, compromised: int = -1, room: int | None = None) -> Path:
    """Writes the recording of one finished episode (``ep``: its begin, steps, scores, flagged steps and
    blamed agents, see :mod:`.content`; ``models`` the model set or its RecordingInfo). With ``room`` (bytes),
    a recording larger than it raises OverBudget and leaves nothing behind."""
    with atomic_path(path) as tmp:  # whole or not at all
        save_episode(tmp, ep, end, RecordingInfo.of(models), compromised)
        size = tmp.stat().st_size
        if room is not None and size > room:
            raise OverBudget(path, size, room)
    return path


class Recorder:
    """Writes recordings to ``folder``: at most ``per_minute`` a minute, and never past ``max_bytes`` on disk.

    The budget counts the ``.rrd`` files of the folder, those already there when the recorder starts
    included (a restarted recorder does not get a fresh budget). Once a recording would not fit, the
    recorder stops writing for good (``budget_reached``) and counts every later episode ``over_budget``.
    Counts: ``written``, ``skipped`` (over the per-minute cap), ``over_budget``, ``failed`` (with the last
    error: disk full, permissions, an episode that cannot be drawn).
    """

    def __init__(self, folder, per_minute: int = 60, max_bytes: int | None = None):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.per_minute, self.max_bytes = per_minute, max_bytes
        self.written = self.skipped = self.over_budget = self.failed = 0
        self.last_error = ""
        self.budget_reached = False
        self.used_bytes = sum(p.stat().st_size for p in self.folder.glob("*.rrd"))
        self._times: deque[float] = deque()

    def record(self, ep, end, models, compromised: int = -1) -> Path | None:
        """The recording's path once written; None when it was skipped, over budget or failed (counted)."""
        if self.budget_reached:
            self.over_budget += 1
            return None
        if not self._within_cap():
            self.skipped += 1
            return None
        path = self.folder / recording_name(end.run, end.episode)
        replaced = path.stat().st_size if path.is_file() else 0
        room = None if self.max_bytes is None else self.max_bytes - self.used_bytes + replaced
        try:
            write_recording(path, ep, end, models, compromised, room)
        except OverBudget:
            self.budget_reached = True
            self.over_budget += 1
            return None
        except Exception as err:  # one bad write must not stop the recorder
            self.failed += 1
            self.last_error = f"{path}: {type(err).__name__}: {err}"
            return None
        self.written += 1
        self.used_bytes += path.stat().st_size - replaced
        return path

    def _within_cap(self) -> bool:
        """True (and the slot taken) when fewer than ``per_minute`` recordings were started in the last minute."""
        now = time.monotonic()
        while self._times and now - self._times[0] > 60.0:
            self._times.popleft()
        if len(self._times) >= self.per_minute:
            return False
        self._times.append(now)
        return True

    def line(self) -> str:
        """The recordings' part of a status line."""
        out = f"recordings {self.written} written"
        if self.skipped:
            out += f", {self.skipped} over the per-minute cap"
        if self.over_budget:
            out += f", {self.over_budget} over the disk budget"
        if self.failed:
            out += f", {self.failed} failed (last: {self.last_error})"
        used = f"{self.used_bytes / MB:.1f}"
        out += f" | disk {used} MB" if self.max_bytes is None else f" | disk {used} of {self.max_bytes / MB:g} MB"
        if self.budget_reached:
            out += ": budget reached, writing stopped"
        return out
