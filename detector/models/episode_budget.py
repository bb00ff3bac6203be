"""The clean-episode budget of a sequential detector: its threshold h from clean validation episodes, so that
the share of clean episodes that alarm is at most ``alpha`` *with confidence*, not only on the sample.

With n clean validation episodes of which x alarm, the one-sided Clopper-Pearson upper bound u(x, n) of the
true clean alarm rate is the p solving

    P(X <= x | n, p) = 1 - confidence,   X ~ Binomial(n, p),

and the threshold is the smallest h whose count x(h) = #{episodes with peak > h} has u(x(h), n) <= alpha:
h = the (x* + 1)-th largest peak, x* = max {x : u(x, n) <= alpha}. With confidence 0 (u = x / n) it lets
floor(alpha n) of the validation episodes themselves alarm (the sample quantile).
"""

from __future__ import annotations

from math import exp, lgamma, log

import numpy as np


def binomial_cdf(x: int, n: int, p: float) -> float:
    """P(X <= x) for X ~ Binomial(n, p), summed in log space (n of many thousands is fine)."""
    if p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 1.0 if x >= n else 0.0
    lp, lq = log(p), log(1.0 - p)
    terms = [lgamma(n + 1) - lgamma(j + 1) - lgamma(n - j + 1) + j * lp + (n - j) * lq for j in range(x + 1)]
    top = max(terms)
    return min(1.0, exp(top) * sum(exp(t - top) for t in terms))


def cp_upper(x: int, n: int, confidence: float = 0.95) -> float:
    """u(x, n) of the module docstring (bisection to 1e-9); x / n when confidence is 0."""
    if confidence <= 0.0:
        return x / n
    if x >= n:
        return 1.0
    lo, hi = x / n, 1.0
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if binomial_cdf(x, n, mid) > 1.0 - confidence else (lo, mid)
    return hi


def allowed_alarms(n: int, alpha: float, confidence: float = 0.95) -> int:
    """x*: the most of ``n`` clean episodes that may alarm with u(x*, n) <= alpha (0 when even 0 is too many
    for the bound: then h is the largest peak)."""
    x = int(np.floor(alpha * n))
    while x > 0 and cp_upper(x, n, confidence) > alpha:
        x -= 1
    return x


def budget_threshold(peaks: np.ndarray, alpha: float, confidence: float = 0.95) -> float:
    """h: the (x* + 1)-th largest of the episodes' peaks, so that at most x* of them exceed it."""
    peaks = np.sort(np.asarray(peaks, np.float64))[::-1]
    return float(peaks[min(allowed_alarms(len(peaks), alpha, confidence), len(peaks) - 1)])
