"""One item ahead: an iterator's next item is built in a background thread while the caller works on the
current one (offline scoring builds chunk k+1's windows while chunk k is scored; parquet reading, numpy and
onnxruntime release the GIL, so on two cores the two overlap). Items come in the iterator's order; an
exception raised by the iterator is raised in the caller at the item where it happened.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from typing import TypeVar

T = TypeVar("T")
_END = object()


def _put(q: queue.Queue, value, stop: threading.Event) -> bool:
    """Puts ``value`` unless the caller stopped first; whether it was put."""
    while not stop.is_set():
        try:
            q.put(value, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def prefetched(items: Iterator[T], ahead: int = 1) -> Iterator[T]:
    q: queue.Queue = queue.Queue(maxsize=ahead)
    stop = threading.Event()

    def work() -> None:
        try:
            for item in items:
                if not _put(q, (item, None), stop):
                    return
        except BaseException as err:  # noqa: BLE001 - handed to the caller, raised there
            _put(q, (_END, err), stop)
            return
        _put(q, (_END, None), stop)

    thread = threading.Thread(target=work, name="marlguard-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item, err = q.get()
            if err is not None:
                raise err
            if item is _END:
                return
            yield item
    finally:
        stop.set()
        thread.join()
