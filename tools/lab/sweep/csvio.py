"""sweep.csv: one row per cell, the same bytes for the same sweep (wall times go to manifest.json instead).

Columns: env, attack, setting, rate (requested), realised_rate, status ("ok" or why the cell did not run),
team_return and return_ci95 (95 % half-width of its mean), drop_pct and drop_ci95 (paired), normalised_drop,
table1_metric and table1_value (the paper's Table 1 metric), adversary_dist (deception), episodes, note.
The clean team is the row (none, none, 0), the random team (random-team, none, 0). Empty cells are None
when read back.
"""

from __future__ import annotations

import csv
from pathlib import Path

COLUMNS = ("env", "attack", "setting", "rate", "realised_rate", "status", "team_return", "return_ci95",
           "drop_pct", "drop_ci95", "normalised_drop", "table1_metric", "table1_value", "adversary_dist",
           "episodes", "note")
TEXT = {"env", "attack", "setting", "status", "table1_metric", "note"}


def measured_row(env: str, metric: str, c, note: str) -> dict:
    """The row of a cell that ran (``c`` a generator.rollout.effect.Cell)."""
    return {"env": env, "attack": c.attack, "setting": c.setting, "rate": c.rate, "realised_rate": c.realised,
            "status": "ok", "team_return": c.team_return, "return_ci95": c.return_ci, "drop_pct": c.drop_pct,
            "drop_ci95": c.drop_ci, "normalised_drop": c.normalised, "table1_metric": metric,
            "table1_value": c.metric, "adversary_dist": c.adversary_dist, "episodes": c.episodes, "note": note}


def refused_row(env: str, metric: str, key: tuple[str, str, float], status: str, note: str) -> dict:
    """The row of a cell the generator refused: its status and the reason, no figures."""
    return {"env": env, "attack": key[0], "setting": key[1], "rate": key[2], "status": status,
            "table1_metric": metric, "note": note}


def cell_key(row: dict) -> str:
    """env/attack/setting/rate: how manifest.json names a cell (its cell_seconds)."""
    return f"{row['env']}/{row['attack']}/{row['setting']}/{row['rate']:g}"


def write_csv(path: Path, rows: list[dict]) -> None:
    with Path(path).open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})


def read_csv(path: Path) -> list[dict]:
    """The rows of a sweep.csv, numbers as floats (empty cells None): what the plots and report read.
    Columns beyond COLUMNS (an older file's ``seconds``) are read too."""
    with Path(path).open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or not set(COLUMNS) <= set(reader.fieldnames):
            raise ValueError(f"{path} is not a sweep.csv (it lacks the columns {', '.join(COLUMNS)})")
        return [{k: (v if k in TEXT else (float(v) if v != "" else None)) for k, v in r.items()} for r in reader]
