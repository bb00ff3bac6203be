"""The one progress protocol: tqdm on a terminal, a log line every ~10 s elsewhere, nothing for short work."""

from __future__ import annotations

import logging

from tqdm import tqdm

from marlguard.streams import progress as prog


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_log_progress_writes_a_line_per_interval_and_a_last_one(caplog):
    clock = Clock()
    bar = prog.LogProgress(100, "reconnaissance", "ep", interval_s=10.0, clock=clock)
    with caplog.at_level(logging.INFO, logger="marlguard.streams.progress"):
        bar.update(10)
        clock.t = 5.0
        bar.update(10)
        assert caplog.messages == []  # nothing before the first interval
        clock.t = 10.0
        bar.set_postfix_str("bc loss 0.1234")
        bar.update(20)
        clock.t = 12.0
        bar.update(60)
        bar.close()
    assert caplog.messages == ["reconnaissance: 40/100 ep (40 %), 4/s, bc loss 0.1234",
                               "reconnaissance: done: 100/100 ep (100 %), 8.33/s, bc loss 0.1234"]


def test_short_work_says_nothing(caplog):
    with caplog.at_level(logging.INFO), prog.progress_bar(5, "fit", "epoch") as bar:
        bar.update(5)
    assert caplog.messages == []


def test_progress_bar_kinds():
    assert isinstance(prog.progress_bar(3, "x"), prog.LogProgress)  # pytest's stderr is not a terminal
    assert isinstance(prog.progress_bar(3, "x", enabled=False), prog.NoProgress)
    with tqdm(total=3, disable=True) as bar:
        assert isinstance(bar, prog.Progress)  # a tqdm bar is a Progress as it is
        assert prog.as_progress(bar, 3, "x") == (bar, False)
    made, owned = prog.as_progress(None, 3, "x")
    assert owned and isinstance(made, prog.Progress)
    assert isinstance(prog.as_progress(False, 3, "x")[0], prog.NoProgress)
