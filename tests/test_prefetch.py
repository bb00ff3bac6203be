"""detector/offline/prefetch.py: items in order, the iterator's error raised at its place, an early stop
that leaves no thread behind."""

from __future__ import annotations

import threading

import pytest

from marlguard.detector.offline.prefetch import prefetched


def test_items_come_in_order():
    assert list(prefetched(iter(range(100)))) == list(range(100))
    assert list(prefetched(iter([]))) == []


def test_an_error_of_the_iterator_is_raised_after_the_items_before_it():
    def items():
        yield 1
        yield 2
        raise ValueError("row 3 out of order")

    got = []
    with pytest.raises(ValueError, match="row 3"):
        for item in prefetched(items()):
            got.append(item)
    assert got == [1, 2]


def test_stopping_early_leaves_no_thread():
    gen = prefetched(iter(range(10_000)))
    assert next(gen) == 0
    gen.close()
    assert not any(t.name == "marlguard-prefetch" for t in threading.enumerate())
