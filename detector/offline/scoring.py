"""Offline scoring of a dataset with a model set, and the paper's Table 3 out of it.

:func:`score_dataset` streams: windows are built chunk by chunk (``detector.windows.stream_windows``) and
scored in batches of ``SCORE_BATCH`` windows at the same rows whatever the chunk size (a multiple of it),
so memory is two chunks' windows (the next one is built while one is scored: detector/offline/prefetch.py) plus, per row, the scores and a :class:`StepIndex`, not the
(rows, window, features) array of the whole dataset. ``workers`` threads score batches at once (onnxruntime,
torch and numpy's large operations release the GIL; by default two when a core is free, else one), each with one thread of its own: BLAS, OpenMP and torch
are held at one thread while a dataset is scored (restored after), since a library that splits a product over
its threads splits it otherwise when another call runs beside it (seen: the SVM's kernel products in the last
bits). So each batch's scores do not depend on which thread scored it or on how many there are: the scores are
the same for any number.
"""

from __future__ import annotations

import math
import os
import warnings
from collections import deque
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from marlguard.detector.models.sequential import sequential_metrics
from marlguard.detector.modelsets.model_set import ModelSet, Scores
from marlguard.detector.offline.alarms import alarm_blamed, alarm_crossings
from marlguard.detector.offline.attribution import alarm_attribution, flag_attribution
from marlguard.detector.offline.evaluation import detection_metrics, wilson
from marlguard.detector.offline.prefetch import prefetched
from marlguard.detector.windows import StepIndex, step_index, stream_windows
from marlguard.streams.artifacts import atomic_path
from marlguard.streams.datasets.dataset import Dataset
from marlguard.streams.records import NO_AGENT

SCORE_BATCH = 16384
"""Windows per model call."""
CHUNK_ROWS = 4 * SCORE_BATCH
"""Rows whose windows are built at once."""
WORKERS = 2
"""The most threads scoring batches at once offline (the two cores issue 14's offline targets name); how many
by default: :func:`default_workers`. Offline only: the live service scores its micro-batches in its own thread."""


def default_workers(cores: int | None = None, load: float | None = None) -> int:
    """WORKERS (at most ``cores``) when the 1-minute load average leaves a core free (load <= cores - 1), else
    1: where every core is busy a second scoring thread only competes with the first (measured at load 10 on 2
    cores: detector/RESULTS.md, "Offline scoring speed (issue 14)")."""
    cores = (os.cpu_count() or 1) if cores is None else cores
    load = os.getloadavg()[0] if load is None else load
    return max(1, min(WORKERS, cores)) if load <= cores - 1 else 1


def _one_thread() -> None:
    """This thread's BLAS, OpenMP and torch at one thread (OpenMP's count is the calling thread's own)."""
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(limits=1)
    # scikit-learn's forests call their `delayed` jobs in this thread outside the Parallel that would carry
    # its config; the config is the default one here, so the warning says nothing about these scores
    warnings.filterwarnings("ignore", message=r".*sklearn\.utils\.parallel\.delayed.*", category=UserWarning)


@contextmanager
def one_thread_each():
    """BLAS, OpenMP and torch at one thread in the caller for the duration (restored after); scoring threads
    set their own (``_one_thread``)."""
    import torch
    from threadpoolctl import threadpool_limits

    before = torch.get_num_threads()
    try:
        with threadpool_limits(limits=1):
            torch.set_num_threads(1)
            yield
    finally:
        torch.set_num_threads(before)


def _batches(ds: Dataset, index: StepIndex, window: int, chunk_rows: int) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """(first row, x, mask) of each batch of SCORE_BATCH windows, in row order."""
    for first, x, mask in prefetched(stream_windows(ds, index, window, chunk_rows)):
        for start in range(0, len(x), SCORE_BATCH):
            yield first + start, x[start:start + SCORE_BATCH], mask[start:start + SCORE_BATCH]


def scored_batches(batches: Iterator, ms: ModelSet, workers: int = 1) -> Iterator[tuple[int, Scores, np.ndarray | None]]:
    """(first row, scores, blamed) of each (first row, x, mask) batch, in order: ``workers`` threads score
    batches at once, the first batch alone in the caller's thread (models build their sessions and indexes at
    first use)."""
    batches = iter(batches)
    for first, x, mask in batches:
        yield first, *ms.score_all(x, mask)
        break
    if workers <= 1:
        for first, x, mask in batches:
            yield first, *ms.score_all(x, mask)
        return
    with ThreadPoolExecutor(workers, thread_name_prefix="marlguard-score", initializer=_one_thread) as pool:
        pending: deque = deque()
        for first, x, mask in batches:
            pending.append((first, pool.submit(ms.score_all, x, mask)))
            if len(pending) > workers:
                first_done, done = pending.popleft()
                yield first_done, *done.result()
        while pending:
            first_done, done = pending.popleft()
            yield first_done, *done.result()


def score_dataset(ds: Dataset, ms: ModelSet, bar=None, chunk_rows: int = CHUNK_ROWS,
                  window: int | None = None, workers: int | None = None) -> tuple[dict, dict, np.ndarray | None, StepIndex]:
    """(scores per model (with ``agents``, the per-agent scores a per-agent sequential detector runs over:
    model_set.Scores), flags per model, attributed agent per row or None, the rows' StepIndex), rows in file
    order; DatasetError for a row out of the order of DATASET.md, before any scoring. Windows hold the
    ``window`` last steps (default: the steps the set's models read, ModelSet.steps_read: the same scores);
    ``workers`` threads score batches at once (default: :func:`default_workers`)."""
    if chunk_rows < 1:
        raise ValueError(f"chunk_rows must be positive, not {chunk_rows}")
    index = step_index(ds)
    scores = Scores({name: np.empty(len(index)) for name in ms.models})
    attributed = None
    workers = default_workers() if workers is None else workers
    with one_thread_each():
        for first, part, blamed in scored_batches(_batches(ds, index, window or ms.steps_read, chunk_rows), ms, workers):
            attributed = _store(scores, attributed, first, part, blamed)
            if bar is not None:
                bar.update(len(part[ms.primary]))
    return scores, ms.flags(scores), attributed, index


def _store(scores: Scores, attributed, first: int, part: Scores, blamed) -> np.ndarray | None:
    """Writes one batch's scores at its rows; the attributed agents (allocated at the first batch with any)."""
    n = len(scores[next(iter(scores))])
    at = slice(first, first + len(part[next(iter(part))]))
    for name in scores:
        scores[name][at] = part[name]
    if part.agents is not None:
        if scores.agents is None:
            scores.agents = np.empty((n, part.agents.shape[1]))
        scores.agents[at] = part.agents
    if blamed is not None:
        if attributed is None:
            attributed = np.full(n, -1, np.int64)
        attributed[at] = blamed
    return attributed


def write_scores(path, ds: Dataset, ms: ModelSet, scores, flags, attributed, alarms=None) -> None:
    """Per row its scores and flags per model, the verdict's flag and attributed agent; with ``alarms`` (the
    dataset's Alarm records, detector/offline/alarms.py) an ``alarm`` column, true at each alarm's step."""
    keys = ds.read_columns(["run", "episode", "t"])
    cols = {name: keys.column(name) for name in ("run", "episode", "t")}
    for name in ms.models:
        cols[f"score_{name}"] = pa.array(scores[name])
        cols[f"flag_{name}"] = pa.array(flags[name])
    cols["flag"] = pa.array(flags[ms.primary])
    if attributed is not None:
        cols["attributed"] = pa.array(attributed.astype(np.int8))
    if alarms is not None:
        at = {(a.run, a.episode, a.t) for a in alarms}
        cols["alarm"] = pa.array([key in at for key in zip(*(keys.column(c).to_pylist() for c in ("run", "episode", "t")),
                                                           strict=True)])
    table = pa.table(cols).replace_schema_metadata({"marlguard.model_set": ms.id, "marlguard.dataset": str(ds.path)})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def sequential_report(ds: Dataset, w: StepIndex, scores, ms, attributed=None) -> list[dict]:
    """The sequential detector per cell (issue 14's sequential alarm): detection = an alarm at or after the
    first override, delay t_alarm - t_first_override, an alarm before it a false alarm; the clean test
    episodes' alarm rate; each with its Wilson interval; attribution of the alarms at or after the first
    override (detector/offline/attribution.py)."""
    if ms.sequential is None:
        return []
    rows_at, _, crossed = alarm_crossings(w, scores, ms)
    blamed = None
    if crossed is not None or attributed is not None:  # per row: whom the alarm there blames
        blamed = np.full(len(w), NO_AGENT, np.int64)
        blamed[rows_at] = alarm_blamed(rows_at, crossed, attributed)
    alarms = dict(zip(w.episode[rows_at].tolist(), w.t[rows_at].tolist(), strict=True))
    clean = w.clean
    clean_episodes = np.unique(w.episode[clean])
    n_clean_alarms = int(np.isin(clean_episodes, w.episode[rows_at]).sum())
    clean_part = {"clean_flagged": n_clean_alarms / len(clean_episodes) if len(clean_episodes) else float("nan"),
                  "clean_alarms": n_clean_alarms, "clean_episodes": len(clean_episodes),
                  "clean_ci95": wilson(n_clean_alarms, len(clean_episodes))}
    out = []
    for a, s, r in w.cells:
        sel = w.in_cell((a, s, r))
        m = sequential_metrics(alarms, w.y[sel], w.episode[sel], w.t[sel], {}, 0)
        n = m["episodes"]
        row = {"model": f"{ms.sequential.statistic}({ms.sequential.base})", "attack": a, "setting": s, "rate": r,
               "realised_rate": float(w.y[sel].mean()), **m, "detected_ci95": wilson(m["detected_n"], n),
               "false_alarm_ci95": wilson(m["false_alarm_n"], n), **clean_part}
        if blamed is not None:
            mine = rows_at[sel[rows_at]]
            row["attribution"] = alarm_attribution(mine, blamed, w.y, w.compromised, w.episode, w.t)
        out.append(row)
    return out


def report(ds: Dataset, w: StepIndex, scores, flags, attributed=None) -> list[dict]:
    """One row per model x cell: the metrics of ARCHITECTURE.md, "Definitions"; attribution (the primary's
    blamed agents, over each model's flags at or after the first override) as {"value", "count"}."""
    clean = w.clean
    rows = []
    for name in scores:
        for a, s, r in w.cells:
            sel = w.in_cell((a, s, r))
            m = detection_metrics(scores[name][sel], flags[name][sel], w.y[sel], w.episode[sel], w.t[sel],
                                  scores[name][clean], flags[name][clean])
            row = {"model": name, "attack": a, "setting": s, "rate": r, **m.row()}
            if attributed is not None:
                row["attribution"] = flag_attribution(flags[name][sel], attributed[sel], w.y[sel],
                                                      w.compromised[sel], w.episode[sel], w.t[sel])
            rows.append(row)
    return rows


def truth_report(ds: Dataset, w: StepIndex, scores, flags, attributed, ms: ModelSet) -> tuple[list[dict], list[dict], str]:
    """(step rows, sequential rows, their printed form): Table 3 and the metrics, or for clean episodes only
    their false alarms, then the sequential detector's table."""
    rows, seq = report(ds, w, scores, flags, attributed), sequential_report(ds, w, scores, ms, attributed)
    parts = [format_table3(rows), format_metrics(rows)] if rows else [format_clean(ds, w, flags)]
    if seq:
        parts.append(format_sequential(seq))
    return rows, seq, "\n".join(parts)


def format_clean(ds: Dataset, w: StepIndex, flags) -> str:
    """For a dataset of clean episodes only: how often each model raises a false alarm."""
    out = [f"clean episodes only ({len(np.unique(w.episode))} episodes, {len(w)} steps): false alarms"]
    for name, f in flags.items():
        per_episode = np.bincount(w.episode, weights=f.astype(float)) > 0
        out.append(f"  {name:14s} {_pct(float(f.mean()))} of steps, {_pct(float(per_episode.mean()))} of episodes flagged")
    return "\n".join(out)


def _pct(x: float) -> str:
    return "   -  " if math.isnan(x) else f"{100 * x:5.1f}%"


def format_table3(rows: list[dict]) -> str:
    """Precision | recall per attack x setting (columns) and rate (rows), one block per model."""
    out = []
    for model in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == model]
        cols = sorted({(r["setting"], r["attack"]) for r in mine})
        out.append(f"{model}: precision | recall per step (negatives: non-overridden steps of attacked episodes); "
                   "rows: the requested rate, (the realised one)")
        out.append("  rate   " + "".join(f"{s + ' ' + a:>28s}" for s, a in cols))
        for rate in sorted({r["rate"] for r in mine}):
            line = f"  {100 * rate:4.0f}%  "
            for s, a in cols:
                hit = [r for r in mine if (r["setting"], r["attack"], r["rate"]) == (s, a, rate)]
                text = (f"{_pct(hit[0]['precision'])} | {_pct(hit[0]['recall'])} ({100 * hit[0]['realised_rate']:.1f})"
                        if hit else "")
                line += f"{text:>28s}"
            out.append(line)
    return "\n".join(out)


def _ci(x: float, ci) -> str:
    return _pct(x) if math.isnan(x) else f"{_pct(x).strip()} [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _share(a: dict | None) -> str:
    """An attribution {"value", "count"}: the share, or its count when too few to report (value None)."""
    if not a:
        return "   -  "
    return f"n={a['count']}" if a["value"] is None else _pct(a["value"])


def format_sequential(rows: list[dict]) -> str:
    head = ("detector", "attack", "setting", "rate", "realised", "episodes", "detected [95% CI]", "delay",
            "false alarms", "attrib.")
    widths = (24, 14, 7, 5, 8, 8, 20, 5, 12, 8)
    out = ["  ".join(f"{h:>{n}s}" for h, n in zip(head, widths, strict=True))]
    for r in rows:
        vals = (r["model"], r["attack"], r["setting"], f"{100 * r['rate']:.0f}%", _pct(r["realised_rate"]),
                str(r["episodes"]), _ci(r["detected"], r["detected_ci95"]), f"{r['median_delay']:.1f}",
                f"{r['false_alarm_n']} ({_pct(r['false_alarms']).strip()})", _share(r.get("attribution")))
        out.append("  ".join(f"{v:>{n}s}" for v, n in zip(vals, widths, strict=True)))
    if rows:
        r = rows[0]
        out.append(f"clean test episodes alarmed: {r['clean_alarms']} of {r['clean_episodes']} = "
                   f"{_ci(r['clean_flagged'], r['clean_ci95'])} (Wilson 95 %)")
    return "\n".join(out)


def format_metrics(rows: list[dict]) -> str:
    head = ("model", "attack", "setting", "rate", "realised", "AUROC", "AUPRC", "pooled", "FPR clean", "FPR att.",
            "ep. det.", "delay", "false al.", "attrib.")
    out = ["  ".join(f"{h:>10s}" for h in head)]
    for r in rows:
        vals = (r["model"], r["attack"], r["setting"], f"{100 * r['rate']:.0f}%", _pct(r["realised_rate"]),
                f"{r['auroc']:.3f}", f"{r['auprc']:.3f}", f"{r['auroc_pooled']:.3f}", _pct(r["fpr_clean"]),
                _pct(r["fpr_attacked"]), _pct(r["episode_detection"]), f"{r['median_delay']:.1f}",
                _pct(r["false_alarm_episodes"]), _share(r.get("attribution")))
        out.append("  ".join(f"{v:>10s}" for v in vals))
    return "\n".join(out)
