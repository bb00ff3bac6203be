"""AUROC with a paired bootstrap 95 % confidence interval over episodes, vectorised and seeded.

Steps of one episode are not independent, so the resampling unit is the episode: replicate b draws E
episodes with replacement (multiplicities c_b,e, multinomial), and every step of episode e weighs c_b,e.
The weighted AUROC of scores s with labels y is

    A_b = sum_{p pos, n neg} w_p w_n (1[s_p > s_n] + 1/2 1[s_p = s_n]) / (sum_p w_p sum_n w_n),

computed over the sorted distinct score values (cumulative negative weight below each value, half of it
at the value), for a block of replicates at once. The same multiplicities serve every score of a cell
(paired), so the interval of a difference A(model) - A(R) is read off the same replicates. With every
weight 1, A is the usual AUROC (ties counted half, as scikit-learn's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REPLICATES = 1000
BLOCK = 64  # replicates computed at once: memory BLOCK x steps float64
LEVEL = 0.95


def episode_weights(episode: np.ndarray, replicates: int, rng: np.random.Generator) -> np.ndarray:
    """(replicates, E) multiplicities of the E distinct episodes of ``episode``, E drawn each time."""
    n = len(np.unique(episode))
    return rng.multinomial(n, np.full(n, 1.0 / n), size=replicates).astype(np.float64)


def weighted_auroc(scores: np.ndarray, y: np.ndarray, episode: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(B,) A_b of the module docstring, step k weighing ``weights[b, episode[k]]`` (``episode`` dense ids,
    ``weights`` (B, E)); NaN where a class weighs 0."""
    order = np.argsort(scores, kind="stable")
    s, pos, ep = np.asarray(scores)[order], np.asarray(y, bool)[order], np.asarray(episode)[order]
    starts = np.flatnonzero(np.r_[True, s[1:] != s[:-1]])
    out = np.empty(len(weights))
    for b in range(0, len(weights), BLOCK):
        w = weights[b:b + BLOCK][:, ep]
        gp = np.add.reduceat(w * pos, starts, axis=1)
        gn = np.add.reduceat(w * ~pos, starts, axis=1)
        below = np.cumsum(gn, axis=1) - gn
        total = gp.sum(axis=1) * gn.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[b:b + BLOCK] = (gp * (below + 0.5 * gn)).sum(axis=1) / total
    return out


@dataclass
class Interval:
    """An AUROC, its bootstrap interval, and (against the reference) the difference and its interval."""

    auroc: float
    low: float
    high: float
    diff: float = float("nan")
    diff_low: float = float("nan")
    diff_high: float = float("nan")


def _bounds(values: np.ndarray) -> tuple[float, float]:
    values = values[np.isfinite(values)]
    if not len(values):
        return float("nan"), float("nan")
    lo, hi = np.quantile(values, [(1 - LEVEL) / 2, (1 + LEVEL) / 2])
    return float(lo), float(hi)


def paired_auroc(scores: dict[str, np.ndarray], y: np.ndarray, episode: np.ndarray, reference: str,
                 seed: int | tuple = 0, replicates: int = REPLICATES) -> dict[str, Interval]:
    """Every score's AUROC with its interval, and its difference from ``scores[reference]``, on the same
    replicates (seeded by ``seed``)."""
    _, dense = np.unique(episode, return_inverse=True)
    rng = np.random.default_rng(seed)
    weights = episode_weights(dense, replicates, rng)
    point = np.ones((1, weights.shape[1]))
    boot = {name: weighted_auroc(s, y, dense, weights) for name, s in scores.items()}
    est = {name: float(weighted_auroc(s, y, dense, point)[0]) for name, s in scores.items()}
    out = {}
    for name in scores:
        iv = Interval(est[name], *_bounds(boot[name]))
        if reference in scores:
            iv.diff = est[name] - est[reference]
            iv.diff_low, iv.diff_high = _bounds(boot[name] - boot[reference])
        out[name] = iv
    return out
