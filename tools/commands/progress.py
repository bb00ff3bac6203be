"""Progress bars of the commands: a tqdm bar on stderr (hidden when stderr is not a terminal), opened on the
first update, so a run refused before it starts shows no empty bar."""

from __future__ import annotations

import sys


class LazyBar:
    """``bar(n)`` advances the bar by n; ``bar.postfix(text)`` sets its postfix; use as a context manager."""

    def __init__(self, **tqdm_kwargs):
        self.kwargs = {"file": sys.stderr, "disable": None, **tqdm_kwargs}
        self.bar = None

    def _open(self):
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(**self.kwargs)
        return self.bar

    def __call__(self, n: int = 1) -> None:
        self._open().update(n)

    def postfix(self, text: str) -> None:
        self._open().set_postfix_str(text)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()


class StageBars:
    """``bars(stage, n, total)``: the library's progress convention, as one bar per stage (a new stage closes
    the previous bar), counting in ``units[stage]`` (default "it"); a ``note`` becomes the bar's postfix."""

    def __init__(self, units: dict[str, str] | None = None):
        self.units, self.stage, self.bar = units or {}, None, None

    def __call__(self, stage: str, n: int, total: int, note: str = "") -> None:
        if stage != self.stage:
            self.close()
            self.stage, self.bar = stage, LazyBar(total=total, desc=stage, unit=self.units.get(stage, "it"))
        if note:
            self.bar.postfix(note)
        self.bar(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
