"""Episode alarms, offline: the alarms the live service raises (detector/live/alarms.py), from a scored dataset.

The model set's sequential detector over its base model's scores of every row (detector/models/sequential.py:
S_t = max(0, S_{t-1} + z_t - k) per episode in t order, the alarm at the first t with S_t > h; or one such
statistic per monitored agent over the base's per-agent scores, detector/models/agent_sequential.py, the alarm
at the first t with max_i S_i,t > h), one Alarm per alarmed episode with the run and episode id of the
dataset, the statistic at that step, the set's threshold, and the agent blamed: the one whose statistic
crossed (per agent), else the one the primary attributes there. ``time_ns`` is 0: an offline alarm has no time of its own.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from marlguard.detector.models.agent_sequential import sequential_input
from marlguard.detector.models.sequential import crossings
from marlguard.detector.modelsets.model_set import ModelSet
from marlguard.detector.windows import StepIndex
from marlguard.streams.artifacts import atomic_path
from marlguard.streams.datasets.dataset import Dataset
from marlguard.streams.records import NO_AGENT, Alarm


def alarm_crossings(index: StepIndex, scores, ms: ModelSet) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(rows of the alarm steps, the statistic at each, the agent whose statistic crossed or None for a
    per-window detector), one row per alarmed episode in episode order; empty when the set has no sequential
    detector. The statistic is advanced row by row with the detector's own step (sequential.crossings)."""
    seq = ms.sequential
    if seq is None:
        return np.zeros(0, np.int64), np.zeros(0), None
    found = crossings(seq, sequential_input(seq, scores), index.episode, index.t)
    rows = np.array([r for r, _, _ in found], np.int64)
    values = np.array([v for _, v, _ in found], np.float64)
    agents = np.array([seq.crossing_agent(s) for _, _, s in found], np.int64) if seq.per_agent else None
    return rows, values, agents


def alarm_rows(index: StepIndex, scores, ms: ModelSet) -> tuple[np.ndarray, np.ndarray]:
    """(rows of the alarm steps, the statistic at each) of :func:`alarm_crossings`."""
    return alarm_crossings(index, scores, ms)[:2]


def alarm_blamed(rows: np.ndarray, crossed: np.ndarray | None, attributed: np.ndarray | None) -> np.ndarray:
    """The agent each alarm blames: the one whose statistic crossed (per-agent detector), else the agent the
    primary attributes at the alarm step (NO_AGENT without one)."""
    if crossed is not None:
        return crossed
    return np.full(len(rows), NO_AGENT, np.int64) if attributed is None else attributed[rows]


def offline_alarms(ds: Dataset, index: StepIndex, scores, attributed: np.ndarray | None,
                   ms: ModelSet) -> list[Alarm]:
    """The Alarm records of a dataset scored by :func:`.scoring.score_dataset` (its scores, attributed agents
    and StepIndex), in episode order."""
    rows, values, crossed = alarm_crossings(index, scores, ms)
    if not len(rows):
        return []
    blamed = alarm_blamed(rows, crossed, attributed).tolist()
    keys = ds.read_columns(["run", "episode"]).take(pa.array(rows))
    runs, episodes = keys.column("run").to_pylist(), keys.column("episode").to_pylist()
    seq = ms.sequential
    return [Alarm(runs[k], int(episodes[k]), int(index.t[row]), seq.base, seq.statistic, float(values[k]), seq.h,
                  int(blamed[k]), ms.id)
            for k, row in enumerate(rows.tolist())]


ALARM_COLUMNS = ("run", "episode", "t", "model", "statistic", "value", "threshold", "attributed", "model_set")


def alarms_table(alarms: list[Alarm]) -> pa.Table:
    """The alarms as a table, one row each, columns ALARM_COLUMNS (the alarm record's fields but its time)."""
    types = {"episode": pa.int64(), "t": pa.int32(), "attributed": pa.int8(), "value": pa.float64(),
             "threshold": pa.float64()}
    return pa.table({c: pa.array([getattr(a, c) for a in alarms], types.get(c, pa.string())) for c in ALARM_COLUMNS})


def write_alarms(path, alarms: list[Alarm], ms: ModelSet, ds: Dataset) -> None:
    table = alarms_table(alarms).replace_schema_metadata({"marlguard.model_set": ms.id,
                                                          "marlguard.dataset": str(ds.path)})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def alarm_line(alarms: list[Alarm], index: StepIndex, ms: ModelSet) -> str:
    """One line: how many episodes alarmed, by which statistic and threshold."""
    n = int(index.episode.max()) + 1 if len(index) else 0
    if ms.sequential is None:
        return f"alarms: model set {ms.id} has no sequential detector"
    seq = ms.sequential
    return (f"alarms: {len(alarms)} of {n} episodes alarmed ({seq.statistic} over {seq.base}, threshold {seq.h:.4g}, "
            f"first crossing)")
