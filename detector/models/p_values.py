"""The conditional p-value of an executed primitive under a distribution over the five primitives, and its
surprisal, shared by the likelihood detectors (``likelihood``: a learnt q; ``policy_check``: the team's pi):

    u_i = sum_k q_i(k) 1[q_i(k) <= q_i(a_i)] / sum_k q_i(k),      s_i = -log u_i

(normalised, so the most likely primitive gets u = 1 and s = 0 exactly). ``surprisal`` works in log space,
s = LSE_k(log q) - LSE_{k: q(k) <= q(a)}(log q), so it stays finite where every q(k) <= q(a) underflows in
float64 (log q(a) < -745: an executed vector far outside what the model learnt, e.g. a hostile publisher's),
where -log of the direct sum is inf and a verdict could not carry it.
"""

from __future__ import annotations

import numpy as np


def _at_most(log_q: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lq = np.asarray(log_q, np.float64)
    k = np.asarray(actions).argmax(axis=-1)
    lq_a = np.take_along_axis(lq, k[..., None], axis=-1)
    return lq, lq <= lq_a


def conditional_p_values(log_q: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """(..., M) u_i for one-hot ``actions`` (..., M, 5) and log-probabilities ``log_q`` (..., M, 5)."""
    lq, keep = _at_most(log_q, actions)
    q = np.exp(lq)
    return np.where(keep, q, 0.0).sum(axis=-1) / q.sum(axis=-1)


def _logsumexp(z: np.ndarray) -> np.ndarray:
    top = z.max(axis=-1, keepdims=True)
    return (top + np.log(np.exp(z - top).sum(axis=-1, keepdims=True)))[..., 0]


def surprisal(log_q: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """(..., M) s_i = -log u_i >= 0, finite for finite ``log_q``."""
    lq, keep = _at_most(log_q, actions)
    return np.maximum(0.0, _logsumexp(lq) - _logsumexp(np.where(keep, lq, -np.inf)))


def surprisal_from_logits(z: np.ndarray, actions: np.ndarray, guard: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) s_i and (N,) near ties from logits ``z`` (N, 5), log q = z - LSE(z), and one-hot ``actions``
    (N, 5), in float64: s = LSE(z) - LSE_{k: z_k <= z_a}(z) (the shift cancels: surprisal's s, to float64
    rounding), each LSE about its own maximum (z_a for the second: finite wherever z is); a near tie is
    another primitive's z_k within ``guard`` of z_a. Primitives on the first axis, so that each operation runs
    over N contiguous values rather than N rows of five."""
    zt = np.ascontiguousarray(np.asarray(z).T, np.float64)
    cols = np.arange(zt.shape[1])
    z_a = zt[np.asarray(actions).argmax(axis=-1), cols]
    top = zt.max(axis=0)
    total = top + np.log(np.exp(zt - top).sum(axis=0))
    d = zt - z_a
    kept = z_a + np.log(np.where(d <= 0.0, np.exp(np.minimum(d, 0.0)), 0.0).sum(axis=0))
    return np.maximum(0.0, total - kept), (np.abs(zt - z_a) <= guard).sum(axis=0) > 1
