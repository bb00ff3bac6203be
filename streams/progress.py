"""The one progress protocol of marlguard's long-running library work.

A library function that runs for long takes a ``progress`` argument (anything with the three methods of
:class:`Progress`; a tqdm bar is one) or, given none, makes one with :func:`progress_bar`. On a terminal
that is a tqdm bar on stderr; otherwise (a log file, a pipe, a test's captured stderr) a reporter that
writes one logging line at most every ``interval_s`` seconds, and nothing at all for work that ends
sooner, so short runs and their one-line errors stay quiet.
"""

from __future__ import annotations

import logging
import sys
import time
from typing import Protocol, runtime_checkable

LOG_INTERVAL_S = 10.0
logger = logging.getLogger(__name__)


@runtime_checkable
class Progress(Protocol):
    """What long work reports to: ``update(n)`` units done, a short status, ``close()`` at the end."""

    def update(self, n: int = 1) -> object: ...

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None: ...

    def close(self) -> None: ...


class NoProgress:
    """Reports nothing (``progress=False``)."""

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> NoProgress:
        return self

    def __exit__(self, *_) -> None:
        self.close()


class LogProgress(NoProgress):
    """``<desc>: <done>/<total> <unit> (<pct>), <rate>/s[, <status>]`` on ``log`` every ``interval_s``
    seconds, and a last line at close if any line was written before."""

    def __init__(self, total: int | None, desc: str, unit: str = "it", interval_s: float = LOG_INTERVAL_S,
                 log: logging.Logger | None = None, clock=time.monotonic):
        self.total, self.desc, self.unit, self.interval_s = total, desc, unit, interval_s
        self.log, self.clock = log or logger, clock
        self.n, self.postfix, self.lines = 0, "", 0
        self.t0 = self.last = clock()

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.clock() - self.last >= self.interval_s:
            self._line()

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = s

    def close(self) -> None:
        if self.lines:
            self._line("done: ")

    def _line(self, prefix: str = "") -> None:
        now = self.clock()
        done = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        pct = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        rate = self.n / max(now - self.t0, 1e-9)
        self.log.info("%s: %s%s %s%s, %.3g/s%s", self.desc, prefix, done, self.unit, pct, rate,
                      f", {self.postfix}" if self.postfix else "")
        self.last, self.lines = now, self.lines + 1


class TerminalProgress(NoProgress):
    """A tqdm bar on stderr; while it is open, log records are written above it rather than through it."""

    def __init__(self, total: int | None, desc: str, unit: str = "it"):
        from tqdm import tqdm
        from tqdm.contrib.logging import logging_redirect_tqdm

        self.bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True, mininterval=0.5)
        self._redirect = logging_redirect_tqdm()
        self._redirect.__enter__()

    def update(self, n: int = 1) -> None:
        self.bar.update(n)

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.bar.set_postfix_str(s, refresh=refresh)

    def close(self) -> None:
        if self._redirect is not None:
            self._redirect.__exit__(None, None, None)
            self._redirect = None
        self.bar.close()


def progress_bar(total: int | None, desc: str, unit: str = "it", enabled: bool = True,
                 log: logging.Logger | None = None) -> Progress:
    """A tqdm bar when stderr is a terminal, else a :class:`LogProgress` on ``log``; ``enabled=False``:
    nothing. Use it as a context manager, or close it."""
    if not enabled:
        return NoProgress()
    if sys.stderr.isatty():
        return TerminalProgress(total, desc, unit)
    return LogProgress(total, desc, unit, log=log)


def as_progress(progress: Progress | bool | None, total: int | None, desc: str, unit: str = "it") -> tuple[Progress, bool]:
    """(the Progress to report to, whether the caller owns it and must close it): a given one is used as
    is; None or True makes one with :func:`progress_bar`; False reports nothing."""
    if isinstance(progress, bool) or progress is None:
        return progress_bar(total, desc, unit, enabled=progress is not False), True
    return progress, False
