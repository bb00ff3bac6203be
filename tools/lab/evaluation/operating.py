"""Operating points set on clean validation data: recall (and precision) at a chosen clean false-positive rate.

The paper states no false-positive rate; its Table 3 implies about 20 % of normal steps flagged
(detector/RESULTS.md, "The operating point"), our sets flag 1 %. To compare like with like, each model gets a
threshold per rate f in FPRS from its scores on clean *validation* episodes (the detector_validation seeds the
shipped sets were calibrated on; never the test episodes):

    b_f = the (1 - f) quantile of the model's clean validation step scores ("higher" order statistic),
    flag_t = s_t > b_f,

and per cell: recall = flagged overridden steps / overridden steps, precision = flagged overridden / flagged
steps of the cell's attacked episodes, and the clean *test* FPR at b_f (a check that validation and test
agree, not a tuning).
"""

from __future__ import annotations

import numpy as np

FPRS = (0.01, 0.20)


def key(fpr: float) -> str:
    return f"{100 * fpr:g}%"


def validation_thresholds(val_scores: dict[str, np.ndarray], fprs=FPRS) -> dict[str, dict[str, float]]:
    """model -> {key(f): b_f} from each model's clean validation scores."""
    return {name: {key(f): float(np.quantile(s, 1 - f, method="higher")) for f in fprs}
            for name, s in val_scores.items()}


def _point(s: np.ndarray, y: np.ndarray, clean_flags: np.ndarray, b: float) -> dict:
    flagged = s > b
    tp, n_flag, pos = int((flagged & y).sum()), int(flagged.sum()), int(y.sum())
    return {"threshold": b, "recall": tp / pos if pos else float("nan"),
            "precision": tp / n_flag if n_flag else float("nan"),
            "fpr_clean_test": float(clean_flags.mean()) if len(clean_flags) else float("nan")}


def operating_rows(w, scores: dict[str, np.ndarray], thresholds: dict[str, dict[str, float]]) -> list[dict]:
    """One row per model x cell of StepIndex ``w``: ``points`` {key(f): threshold, recall, precision, clean
    test FPR}."""
    clean = w.clean
    rows = []
    for name, per_fpr in thresholds.items():
        s = np.asarray(scores[name], float)
        for cell in w.cells:
            sel = w.in_cell(cell)
            y = w.y[sel].astype(bool)
            points = {k: _point(s[sel], y, s[clean] > b, b) for k, b in per_fpr.items()}
            rows.append({"model": name, "attack": cell[0], "setting": cell[1], "rate": cell[2],
                         "realised_rate": float(y.mean()), "points": points})
    return rows


def format_operating(rows: list[dict]) -> str:
    """The printed table: per model x cell, recall (and precision) at each validation-set operating point."""
    keys = list(rows[0]["points"]) if rows else []
    out = ["operating points from clean validation episodes: precision | recall per step at each clean FPR "
           "(the clean test FPR there in brackets)",
           f"{'model':>14s}  {'attack':>14s}  {'setting':>7s}  {'rate':>5s}  {'realised':>8s}"
           + "".join(f"  {'at ' + k:>28s}" for k in keys)]
    for r in rows:
        line = (f"{r['model'][:14]:>14s}  {r['attack'][:14]:>14s}  {r['setting']:>7s}  {100 * r['rate']:4.0f}%  "
                f"{100 * r['realised_rate']:7.1f}%")
        for k in keys:
            p = r["points"][k]
            text = f"{_pr(p['precision'], p['recall'])} ({100 * p['fpr_clean_test']:.1f})"
            line += f"  {text:>28s}"
        out.append(line)
    return "\n".join(out)


def _pr(precision: float, recall: float) -> str:
    def pct(x: float) -> str:
        return "-" if np.isnan(x) else f"{100 * x:.1f}"

    return f"{pct(precision)} | {pct(recall)}"
