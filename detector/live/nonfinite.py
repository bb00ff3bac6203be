"""A model's non-finite score never stops the live detector: it is clipped, flagged and reported per step.

For model m and row k of a micro-batch the verdict carries s'_k:

    s'_k = s_k        if s_k is finite
           +CLIP      if s_k is NaN or +inf   (fails closed: a model that cannot judge a step does not clear it)
           -CLIP      if s_k is -inf

(CLIP = 1e30: finite on the wire and in the CUSUM's sums, far above every calibrated threshold), and the step
is reported on the diagnostics key with reason ``nonfinite_score:<m>`` naming the step, its episode and the
raw value, counted once a step and model among the detector's rejects. The other rows of the micro-batch are
judged as they were. Before this guard a non-finite score made the verdict encoder raise and the detector stop.
"""

from __future__ import annotations

import numpy as np

from marlguard.detector.modelsets.model_set import Scores
from marlguard.streams.transport import keys

CLIP = 1e30
REASON = "nonfinite_score"


def _clipped(values) -> np.ndarray:
    values = np.asarray(values, np.float64)
    return np.where(np.isneginf(values), -CLIP, np.where(np.isfinite(values), values, CLIP))


def clip_scores(scores: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(scores with every non-finite value clipped as above, {model: rows that were non-finite}). A set's
    per-agent scores (model_set.Scores.agents, what a per-agent sequential detector sums) are kept, clipped
    the same way (a non-finite agent score makes its model's score non-finite too, which is what is reported)."""
    out, bad = {}, {}
    for name, values in scores.items():
        wrong = ~np.isfinite(np.asarray(values, np.float64))
        if wrong.any():
            bad[name] = np.flatnonzero(wrong)
        out[name] = _clipped(values)
    if isinstance(scores, Scores):
        out = scores.updated(out)
        if out.agents is not None:
            out.agents = _clipped(out.agents)
    return out, bad


def guard_batch(sub, env: str, batch: list, scores: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The micro-batch's scores, clipped; each non-finite (step, model) reported through ``sub.reject``.
    ``batch`` rows are (episode, step record, ...) as the service keeps them."""
    clipped, bad = clip_scores(scores)
    for name, rows in bad.items():
        raw = np.asarray(scores[name], np.float64)
        for k in rows.tolist():
            ep, rec = batch[k][0], batch[k][1]
            key = keys.stream_key(env, keys.shard_of(rec.episode, ep.begin.n_shards), rec.run, "step")
            sub.reject(f"{REASON}:{name}", key, f"step {rec.t} of {rec.run}/{rec.episode}: model {name} scored "
                                                f"{raw[k]}; its verdict carries {clipped[name][k]:g}")
    return clipped
