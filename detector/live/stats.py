"""Running figures of the live detector: throughput, flags, latency percentiles, live precision/recall."""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from marlguard.streams.records import Truth


class LiveStats:
    def __init__(self, latency_window: int = 20_000, with_truth: bool = True, max_unmatched: int = 100_000):
        self.steps = self.flagged = self.episodes = self.flagged_episodes = self.incomplete = 0
        self.alarmed_episodes = 0  # ended episodes with an alarm (the sequential detector's, live/alarms.py)
        self.latency_ms: deque[float] = deque(maxlen=latency_window)
        self.t0 = time.monotonic()
        self._last_steps, self._last_t = 0, self.t0
        # live confusion counts against truth: verdict and label meet in whichever order they arrive
        self.tp = self.fp = self.fn = self.tn = 0
        self._flags: dict[tuple, bool] = {}
        self._labels: dict[tuple, bool] = {}
        # Without a truth subscription no label ever comes: keeping each flag for one leaked ~0.2 MiB/s in a
        # soak at 500 steps/s. With one, a label or verdict lost on the way waits at most max_unmatched others.
        self.with_truth, self.max_unmatched = with_truth, max_unmatched

    def verdicts(self, steps: list, flags: np.ndarray, sent_ns: list) -> None:
        """Counts a micro-batch of verdicts (``steps`` the Step records judged, ``flags`` their flags) and
        their publish-to-verdict latencies."""
        now = time.time_ns()
        self.steps += len(steps)
        self.flagged += int(flags.sum())
        self.latency_ms.extend((now - s) / 1e6 for s in sent_ns if s is not None)
        if self.with_truth:
            for rec, flag in zip(steps, flags.tolist(), strict=True):
                self._meet((rec.run, rec.episode, rec.t), flag=flag)

    def truth(self, t: Truth) -> None:
        self._meet((t.run, t.episode, t.t), label=t.overridden)

    def _meet(self, key, flag=None, label=None) -> None:
        if flag is not None:
            if key not in self._labels:
                self._flags[key] = flag
                _cap(self._flags, self.max_unmatched)
                return
            label = self._labels.pop(key)
        else:
            if key not in self._flags:
                self._labels[key] = label
                _cap(self._labels, self.max_unmatched)
                return
            flag = self._flags.pop(key)
        self.tp += flag and label
        self.fp += flag and not label
        self.fn += label and not flag
        self.tn += not flag and not label

    def latency(self) -> tuple[float, float]:
        if not self.latency_ms:
            return float("nan"), float("nan")
        arr = np.fromiter(self.latency_ms, float)
        return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))

    def line(self, open_episodes: int, rejects, lag: int, peak_lag: int) -> str:
        now = time.monotonic()
        rate = (self.steps - self._last_steps) / max(now - self._last_t, 1e-9)
        self._last_steps, self._last_t = self.steps, now
        p50, p99 = self.latency()
        parts = [f"{rate:,.0f} steps/s", f"{self.steps} steps", f"{open_episodes} open", f"{self.episodes} ended",
                 f"{self.flagged_episodes} flagged", f"{self.alarmed_episodes} alarmed", f"lag {lag} (peak {peak_lag})", f"latency p50 {p50:.1f} ms p99 {p99:.1f} ms"]
        if self.incomplete:
            parts.append(f"{self.incomplete} incomplete")
        if self.tp + self.fp + self.fn:
            prec = self.tp / (self.tp + self.fp) if self.tp + self.fp else float("nan")
            rec = self.tp / (self.tp + self.fn) if self.tp + self.fn else float("nan")
            parts.append(f"precision {prec:.1%} recall {rec:.1%} false alarms {self.fp}")
        if rejects:
            parts.append("rejected " + ", ".join(f"{k} {v}" for k, v in sorted(rejects.items())))
        return "detect: " + " | ".join(parts)


def _cap(d: dict, most: int) -> None:
    """Drops the oldest entries beyond ``most`` (dicts keep insertion order)."""
    while len(d) > most:
        del d[next(iter(d))]
