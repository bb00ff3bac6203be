"""Rerun recordings of flagged episodes, written off the detector's scoring path.

One ``.rrd`` per flagged episode (what it holds: :mod:`.content`), written whole or not at all (temporary
file, then rename). Only flagged episodes are recorded, and only when they end, so unflagged ones cost no
Rerun memory; a cap on recordings per minute keeps disks safe (skipped ones are counted, never silently).
"""

from __future__ import annotations

import multiprocessing
import queue
import time
from collections import deque
from pathlib import Path

from marlguard.detector.recording.content import RecordingInfo, save_episode
from marlguard.streams.artifacts import atomic_path

__all__ = ["Recorder", "RecordingInfo", "recording_name", "write_recording"]


def recording_name(run: str, episode: int) -> str:
    return f"episode-{run}-{episode}.rrd"


def write_recording(path: Path, ep, end, models, compromised: int = -1) -> Path:
    """Writes the recording of one finished episode (``ep``: a LiveEpisode with steps and scores; ``models``
    the model set or its RecordingInfo)."""
    with atomic_path(path) as tmp:  # whole or not at all
        save_episode(tmp, ep, end, RecordingInfo.of(models), compromised)
    return path


class Recorder:
    """Writes flagged episodes to ``folder``, at most ``per_minute`` recordings per minute.

    With ``background`` (the live detector's way) a writer *process* builds and saves the files: building a
    recording holds a GIL for milliseconds, which in a thread of the detector showed up in its latency. The
    counts of written and failed recordings come back as they finish; :meth:`close` waits for every accepted
    one. A recording that fails (disk full, permissions) is counted in ``failed`` with its last error.
    """

    def __init__(self, folder, per_minute: int = 60, background: bool = False):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.per_minute = per_minute
        self.written = self.skipped = self.failed = 0
        self.last_error = ""
        self._times: deque[float] = deque()
        self._jobs = self._results = self._process = None
        if background:
            ctx = multiprocessing.get_context("spawn")  # no fork of a process holding Zenoh and torch threads
            self._jobs, self._results = ctx.Queue(), ctx.Queue()
            self._process = ctx.Process(target=_writer_main, args=(self._jobs, self._results), daemon=True,
                                        name="marlguard-recorder")
            self._process.start()

    def record(self, ep, end, models, compromised: int = -1) -> Path | None:
        now = time.monotonic()
        while self._times and now - self._times[0] > 60.0:
            self._times.popleft()
        if len(self._times) >= self.per_minute:
            self.skipped += 1
            return None
        self._times.append(now)
        path = self.folder / recording_name(end.run, end.episode)
        if self._jobs is not None:
            self._jobs.put((path, ep, end, RecordingInfo.of(models), compromised))
            self.poll()
            return path
        return path if self._count(_write(path, ep, end, models, compromised)) else None

    def _count(self, error: str | None) -> bool:
        """Counts one finished recording (``error`` None: written); True when it was written."""
        if error is None:
            self.written += 1
            return True
        self.failed += 1
        self.last_error = error
        return False

    def poll(self) -> None:
        """Takes in the results of recordings finished in the background so far."""
        while self._results is not None:
            try:
                self._count(self._results.get_nowait())
            except queue.Empty:
                return

    def close(self) -> None:
        """Waits for the recordings accepted so far (background mode)."""
        if self._process is None:
            return
        self._jobs.put(None)
        self._process.join()
        self.poll()
        self._process = self._jobs = self._results = None


def _write(path, ep, end, models, compromised) -> str | None:
    """None when written, else the one-line error (one bad write must not stop the detector)."""
    try:
        write_recording(path, ep, end, models, compromised)
    except Exception as err:
        return f"{path}: {type(err).__name__}: {err}"
    return None


def _writer_main(jobs, results) -> None:
    """The background writer process: one recording per job until None."""
    while (job := jobs.get()) is not None:
        results.put(_write(*job))
