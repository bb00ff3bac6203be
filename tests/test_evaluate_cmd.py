"""`marlguard evaluate` end to end on a tiny grid: test cells generated, scored with the shipped set, reported."""

from __future__ import annotations

import json
import subprocess

from tests.conftest import marlguard


def test_evaluate_reports_every_cell_and_says_which_it_could_not_run(tmp_path):
    out = tmp_path / "eval"
    done = subprocess.run(marlguard("evaluate", "--env", "deception", "--episodes", "6", "--attacks", "random,stealthy",
                                    "--settings", "white", "--rates", "0.5,1.0", "--validation-episodes", "40",
                                    "--out", str(out)),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    result = json.loads((out / "evaluation.json").read_text())
    cells = {(r["attack"], r["rate"]) for r in result["steps"]}
    assert cells == {("random", 0.5), ("random", 1.0), ("stealthy", 0.5)}
    # stealthy overrides only plausible actions and cannot reach 100 %: reported, not crashed
    assert [(s["attack"], s["rate"]) for s in result["skipped"]] == [("stealthy", 1.0)]
    assert "reaches at most" in result["skipped"][0]["why"]
    md = (out / "evaluation.md").read_text()
    assert "(77 \\| 97)" in md  # the paper's deception white-box random 50 % cell beside ours
    # every cell: requested and realised rate, what is new in it, recall at 1 % and 20 % clean FPR (validation)
    assert all(0.0 < r["realised_rate"] <= 1.0 for r in result["steps"] + result["sequential"])
    assert {r["attack"]: r["new"] for r in result["steps"] if r["rate"] == 0.5} == {
        "random": "trained", "stealthy": "timing + ranking source"}
    assert result["validation"]["episodes"] == 40
    points = {(p["attack"], p["rate"]): p["points"] for p in result["operating_points"]}
    assert set(points) == cells and all(set(p) == {"1%", "20%"} for p in points.values())
    assert all(p["20%"]["recall"] >= p["1%"]["recall"] for p in points.values())
    assert "| random | 50% | " in md and "recall @1 % FPR" in md and "What is new in each attack" in md
    assert all(0.0 <= r["fpr_clean"] <= 1.0 for r in result["steps"])
    # the white-box reference beside every model (rate 1.0 has no negative step: no AUROC there)
    ref = {r["score"]: r for r in result["reference"] if (r["attack"], r["rate"]) == ("random", 0.5)}
    from marlguard.detector.modelsets.model_set import load_model_set
    from marlguard.detector.modelsets.shipped import shipped_model_set_dir

    shipped = load_model_set(shipped_model_set_dir("deception", result["execution"])).models
    assert set(ref) == {"R", "raw -log pi", "own (needs the truth)", "policy_check", *shipped}
    assert abs(ref["policy_check"]["auroc"] - ref["R"]["auroc"]) < 1e-3 and ref["R"]["share_of_R"] == 1.0
    assert all(r["low"] <= r["auroc"] <= r["high"] for r in result["reference"])
    assert "Beside the white-box reference R" in md
    pivot = next(line for line in md.splitlines() if line.startswith("| random | white | 50% |"))
    assert f"| {ref['R']['auroc']:.3f} |" in pivot and f"{ref['policy_check']['auroc']:.3f}**" in pivot  # one row a cell
