"""`marlguard sweep` on a tiny grid: one CSV row per cell, refusals as statuses, valid PNGs, rate 0 = clean."""

from __future__ import annotations

import hashlib
import json

import matplotlib.image

from marlguard.tools.cli import main
from marlguard.tools.lab.sweep.csvio import read_csv

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_quick_sweep_rows_plots_and_rate_zero_is_clean(tmp_path, capsys):
    rc = main(["sweep", "--env", "spread", "--quick", "--episodes", "40", "--attacks", "random,stealthy",
               "--rates", "0,0.75", "--out", str(tmp_path)])  # the default execution, sampled
    assert rc == 0
    rows = read_csv(tmp_path / "sweep.csv")
    by_key = {(r["attack"], r["setting"], r["rate"]): r for r in rows}
    assert len(by_key) == len(rows) == 2 + 2 * 2 * 2  # clean, random team, attacks x settings x rates
    clean = by_key[("none", "none", 0.0)]
    assert clean["status"] == "ok" and clean["drop_pct"] == 0.0 and clean["episodes"] == 40

    for attack in ("random", "stealthy"):
        zero = by_key[(attack, "white", 0.0)]
        assert zero["status"] == "ok" and zero["realised_rate"] == 0.0
        assert zero["team_return"] == clean["team_return"] and abs(zero["drop_pct"]) < 1e-9
    half = by_key[("random", "white", 0.75)]
    assert abs(half["realised_rate"] - 0.75) < 0.05 and half["drop_pct"] - half["drop_ci95"] > 0
    assert half["table1_metric"] == "occupied_landmarks" and half["table1_value"] < clean["table1_value"]
    assert "seconds" not in half  # wall times live in manifest.json, so sweep.csv is reproducible byte for byte

    # The shipped sampled spread table of the white-box stealthy attack does not reach 0.75 (read its
    # max_rate in generator/attacks/calibrations/sampled/): refused with the table's own reason.
    capped = by_key[("stealthy", "white", 0.75)]
    assert capped["status"] == "rate unreachable" and "reaches at most" in capped["note"]
    assert capped["team_return"] is None
    for key, r in by_key.items():  # black-box cells run, or say why not (models not in this install)
        if key[1] == "black":
            assert r["status"] == "ok" or r["note"], r

    for name in ("fig4_spread_white.png", "table1_spread.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == PNG_MAGIC
        h, w, _ = matplotlib.image.imread(tmp_path / name).shape
        assert h > 200 and w > 300
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["files"]["sweep.csv"] == hashlib.sha256((tmp_path / "sweep.csv").read_bytes()).hexdigest()
    assert manifest["episodes_per_cell"] == 40 and "--rates 0,0.75" in manifest["command"]
    assert manifest["cell_seconds"]["spread/random/white/0.75"] > 0
    assert set(manifest["cell_seconds"]) == {f"spread/{a}/{s}/{r:g}" for (a, s, r), c in by_key.items()
                                             if c["status"] == "ok"}
    out = capsys.readouterr().out
    assert "ours [paper Table 1]" in out and "not run: spread white-box, rate unreachable" in out


def test_sweep_of_a_given_team_lists_untrained_adversary_cells(tmp_path):
    """--team plays a team from a folder (here the shipped one's); with an --adversary folder that holds no
    policy, the adversarial cells are refused as "not trained", saying how to train one."""
    from marlguard.generator.maddpg.team import shipped_team_dir

    empty = tmp_path / "no-policies"
    empty.mkdir()
    rc = main(["sweep", "--env", "deception", "--team", str(shipped_team_dir("deception")), "--quick",
               "--episodes", "20", "--attacks", "random,adversarial", "--settings", "white", "--rates", "0.5",
               "--adversary", str(empty), "--out", str(tmp_path / "out")])
    assert rc == 0
    rows = {(r["attack"], r["rate"]): r for r in read_csv(tmp_path / "out" / "sweep.csv")}
    assert rows[("random", 0.5)]["status"] == "ok"
    refused = rows[("adversarial", 0.5)]
    assert refused["status"] == "not trained" and "train-adversary" in refused["note"]
    assert main(["sweep", "--env", "all", "--team", str(empty), "--out", str(tmp_path / "x")]) == 2
