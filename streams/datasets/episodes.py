"""The episodes table: one row per episode, its begin and end fields, metrics and truth summary.

Columns (``streams/DATASET.md``): ``run`` string, ``episode`` int64, ``seed`` int64, ``episode_len`` int32,
``n_shards`` int32, ``complete`` bool; from the end record (null when it never came): ``n_steps`` int32,
``team_return`` float64, ``agent_returns`` (fixed-size list of N float64), one float64 column per
environment metric (``ENV_METRICS``), ``attack_rate`` float64 (realised), ``final_agent_pos`` (2N float64),
``final_landmark_pos`` (2L float64); with truth, the truth summary of the steps written (null when none
were): ``attack`` string, ``setting`` string, ``rate`` float64 (requested), ``compromised`` int8,
``overridden_steps`` int32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from marlguard.streams.datasets.schema import ENV_METRICS, EpisodeInfo
from marlguard.streams.envspec import EnvSpec

BEGIN_COLUMNS = ("run", "episode", "seed", "episode_len", "n_shards", "complete")
TRUTH_SUMMARY = ("attack", "setting", "rate", "compromised", "overridden_steps")


def episode_schema(spec: EnvSpec, has_truth: bool) -> pa.Schema:
    """The Arrow schema of the episodes table of ``spec``'s environment."""
    n, n_lm = spec.n_agents, spec.n_landmarks
    cols = [pa.field("run", pa.string()), pa.field("episode", pa.int64()), pa.field("seed", pa.int64()),
            pa.field("episode_len", pa.int32()), pa.field("n_shards", pa.int32()), pa.field("complete", pa.bool_()),
            pa.field("n_steps", pa.int32()), pa.field("team_return", pa.float64()),
            pa.field("agent_returns", pa.list_(pa.float64(), n))]
    cols += [pa.field(name, pa.float64()) for name in ENV_METRICS[spec.name]]
    cols += [pa.field("attack_rate", pa.float64()), pa.field("final_agent_pos", pa.list_(pa.float64(), 2 * n)),
             pa.field("final_landmark_pos", pa.list_(pa.float64(), 2 * n_lm))]
    if has_truth:
        cols += [pa.field("attack", pa.string()), pa.field("setting", pa.string()), pa.field("rate", pa.float64()),
                 pa.field("compromised", pa.int8()), pa.field("overridden_steps", pa.int32())]
    return pa.schema(cols)


def metrics_problem(info: EpisodeInfo, spec: EnvSpec) -> str | None:
    """Why ``info`` cannot be a row of a ``spec`` episodes table (a metric without a column), or None."""
    unknown = sorted(set(info.metrics) - set(ENV_METRICS[spec.name]))
    if unknown:
        return (f"episode {info.run}/{info.episode}: metrics {', '.join(unknown)} are not {spec.name}'s "
                f"({', '.join(ENV_METRICS[spec.name])})")
    return None


@dataclass
class TruthSummary:
    """What the truth labels of an episode's written steps say: its cell, its agent, how many overrides."""

    attack: str
    setting: str
    rate: float
    compromised: int
    overridden_steps: int


class TruthTally:
    """Truth summaries of episodes whose steps were written and whose episode row has not been yet."""

    def __init__(self):
        self._open: dict[tuple[str, int], TruthSummary] = {}

    def add_row(self, run: str, episode: int, truth) -> None:
        summary = self._open.get((run, episode))
        if summary is None:
            self._open[(run, episode)] = TruthSummary(truth.attack, truth.setting, truth.rate, truth.compromised,
                                                      int(truth.overridden))
        else:
            summary.overridden_steps += int(truth.overridden)

    def add_table(self, steps: pa.Table) -> None:
        """The truth columns of step rows just written (a table in the step layout)."""
        grouped = steps.group_by(["run", "episode"], use_threads=False).aggregate(
            [("overridden", "sum"), ("attack", "first"), ("setting", "first"), ("rate", "first"),
             ("compromised", "first")])
        cols = {name: grouped.column(name).to_pylist() for name in grouped.column_names}
        for k, key in enumerate(zip(cols["run"], cols["episode"], strict=True)):
            summary = self._open.get(key)
            if summary is None:
                self._open[key] = TruthSummary(cols["attack_first"][k], cols["setting_first"][k], cols["rate_first"][k],
                                               cols["compromised_first"][k], int(cols["overridden_sum"][k]))
            else:
                summary.overridden_steps += int(cols["overridden_sum"][k])

    def pop(self, run: str, episode: int) -> TruthSummary | None:
        return self._open.pop((run, episode), None)


def episodes_table(rows: list[tuple[EpisodeInfo, TruthSummary | None]], spec: EnvSpec, has_truth: bool) -> pa.Table:
    """The episodes table of ``rows`` (an episode and its truth summary, None when no step was written)."""
    infos = [info for info, _ in rows]
    ended = [info if info.complete else None for info in infos]
    cols: dict[str, list] = {name: [getattr(i, name) for i in infos] for name in BEGIN_COLUMNS}
    cols["n_steps"] = [e and e.n_steps for e in ended]
    cols["team_return"] = [e and e.team_return for e in ended]
    cols["agent_returns"] = [e and list(e.agent_returns) for e in ended]
    for name in ENV_METRICS[spec.name]:
        cols[name] = [e and e.metrics.get(name) for e in ended]
    cols["attack_rate"] = [e and e.attack_rate for e in ended]
    cols["final_agent_pos"] = [e and [x for p in e.final_agent_pos for x in p] for e in ended]
    cols["final_landmark_pos"] = [e and [x for p in e.final_landmark_pos for x in p] for e in ended]
    if has_truth:
        for name in TRUTH_SUMMARY:
            cols[name] = [s and getattr(s, name) for _, s in rows]
    schema = episode_schema(spec, has_truth)
    return pa.Table.from_arrays([pa.array(cols[f.name], f.type) for f in schema], schema=schema)


def episode_infos(table: pa.Table, spec: EnvSpec) -> list[EpisodeInfo]:
    """The episodes of an episodes table, in its row order (null end fields: the defaults of an incomplete one)."""
    cols = {name: table.column(name).to_pylist() for name in table.column_names}
    metric_names = [m for m in ENV_METRICS[spec.name] if m in cols]
    out = []
    for k in range(table.num_rows):
        info = EpisodeInfo(*(cols[name][k] for name in BEGIN_COLUMNS))
        if cols["n_steps"][k] is not None:
            info.n_steps, info.team_return = cols["n_steps"][k], cols["team_return"][k]
            info.agent_returns = list(cols["agent_returns"][k])
            info.metrics = {m: cols[m][k] for m in metric_names if cols[m][k] is not None}
            info.attack_rate = cols["attack_rate"][k]
            info.final_agent_pos = _pairs(cols["final_agent_pos"][k])
            info.final_landmark_pos = _pairs(cols["final_landmark_pos"][k])
        out.append(info)
    return out


def _pairs(flat: list[float]) -> list[list[float]]:
    return np.asarray(flat, dtype=np.float64).reshape(-1, 2).tolist()
