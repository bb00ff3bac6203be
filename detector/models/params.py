"""Rules for detector parameters, checked at the start of ``fit`` (sklearn's convention: ``__init__`` only
stores its arguments, ``fit`` validates them) and when a saved model is loaded.

Each rule says what is wrong with a value in words, and gives a value it rejects (for the conformance
checks, which show every parameter is validated).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass


@dataclass(frozen=True)
class Interval:
    """A number of type ``kind`` (int or float) with ``low <= value <= high`` (``low < value`` when
    ``open_low``); a bound of None is no bound."""

    kind: type
    low: float | None = None
    high: float | None = None
    open_low: bool = False

    def problem(self, value) -> str | None:
        number = numbers.Integral if self.kind is int else numbers.Real
        if isinstance(value, bool) or not isinstance(value, number) or math.isnan(value):
            return "must be an integer" if self.kind is int else "must be a number"
        if self.low is not None and (value <= self.low if self.open_low else value < self.low):
            return f"must be {'>' if self.open_low else '>='} {self.low}"
        if self.high is not None and value > self.high:
            return f"must be <= {self.high}"
        return None

    def invalid(self):
        if self.low is not None:
            return self.kind(self.low) if self.open_low else self.kind(self.low - 1)
        return self.kind(self.high + 1) if self.high is not None else "not a number"


@dataclass(frozen=True)
class OneOf:
    """One of ``options``."""

    options: tuple

    def problem(self, value) -> str | None:
        return None if value in self.options else f"must be one of {', '.join(map(str, self.options))}"

    def invalid(self):
        return "no such option"


Rule = Interval | OneOf


def positive_int() -> Interval:
    return Interval(int, 1)


def positive_real() -> Interval:
    return Interval(float, 0.0, open_low=True)
