"""`marlguard reproduce --quick`: every part of the results documents regenerated in-process, small; the
expected time said first; the full run's figures are those of the documents (checked by hand, minutes)."""

from __future__ import annotations

import json

import pytest

from marlguard.tools.cli import main
from marlguard.tools.lab.sweep.csvio import read_csv


@pytest.mark.timeout(120)
def test_quick_reproduction_writes_every_part(tmp_path, capsys):
    out = tmp_path / "repro"
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[0].startswith("reproducing 7 results") and "estimated from the episode counts" in printed

    teams = json.loads((out / "teams" / "teams.json").read_text())
    assert set(teams) == {"spread", "deception"} and all(t["episodes"] == 50 for t in teams.values())
    rows = read_csv(out / "generator" / "results" / "sweep.csv")
    assert {r["env"] for r in rows} == {"spread", "deception"} and all(r["episodes"] in (20, None) for r in rows)
    assert (out / "generator" / "results" / "fig4_spread_white.png").is_file()
    planned = read_csv(out / "generator" / "planned50" / "sweep.csv")
    assert {r["attack"] for r in planned} == {"none", "random-team", "planned"}
    for env in ("spread", "deception"):
        ev = json.loads((out / "detector" / "results" / env / "evaluation.json").read_text())
        assert ev["steps"] and "adversarial" not in {r["attack"] for r in ev["steps"]}
        adv = json.loads((out / "detector" / "results" / env / "adversarial" / "evaluation.json").read_text())
        assert {r["attack"] for r in adv["steps"]} == {"adversarial"}
    summary = json.loads((out / "reproduce.json").read_text())
    assert summary["quick"] and len(summary["parts"]) == 7
    assert all(p["expected_s"] > 0 and "same_as_shipped" not in p for p in summary["parts"])
