"""The results document's markdown tables from a sweep.csv: the shipped sampled sweep, read back."""

from __future__ import annotations

from pathlib import Path

from marlguard.tools.lab.sweep import markdown
from marlguard.tools.lab.sweep.csvio import read_csv

SHIPPED = Path(__file__).resolve().parents[1] / "generator" / "results" / "sampled" / "sweep.csv"


def _row(attack: str, setting: str, rate: float, drop: float, ci: float = 1.0) -> dict:
    return {"env": "spread", "attack": attack, "setting": setting, "rate": rate, "realised_rate": rate,
            "status": "ok", "team_return": -10.0, "return_ci95": 0.2, "drop_pct": drop, "drop_ci95": ci,
            "normalised_drop": drop / 200, "table1_metric": "occupied_landmarks", "table1_value": 1.0,
            "adversary_dist": None, "episodes": 1000, "note": ""}


def test_gap_says_which_cells_are_within_ten_points():
    rows = [_row("random", "white", 0.5, 50.0), _row("random", "black", 0.5, 41.0, 2.0),
            _row("timed", "white", 0.5, 50.0), _row("timed", "black", 0.5, 39.0),
            _row("timed", "black", 0.75, 60.0)]  # no white-box twin: no gap row
    lines = markdown.gap(rows, "spread")
    assert len(lines) == 2 + 2
    assert lines[2].endswith("| -9.0 ± 2.2 | yes |") and lines[3].endswith("| -11.0 ± 1.4 | no |")


def test_the_shipped_sampled_sweep_renders_every_env_and_setting():
    rows = read_csv(SHIPPED)
    text = markdown.document(rows)
    for env in ("spread", "deception"):
        for setting in ("white", "black"):
            assert f"### {env}, {setting}-box" in text
    assert "[1.611]" in text and "[0.163]" in text  # the paper's Table 1 beside ours
    ran = [r for r in rows if r["status"] == "ok" and r["rate"] > 0 and r["setting"] != "none"]
    assert text.count("\n| spread |") + text.count("\n| deception |") >= len(ran)
