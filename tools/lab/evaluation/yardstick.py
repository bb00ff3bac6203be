"""Every model beside the white-box reference R (tools/lab/evaluation/reference.py): per attack x setting x
rate cell, each score's AUROC per step within the cell's attacked episodes with a paired bootstrap 95 % CI
(bootstrap.py), its difference from R's on the same replicates, its recall at a 1 % clean false-positive
rate and that recall's share of R's.

The 1 % point of a score is the 99th percentile of its values on the evaluation's clean test episodes (the
same episodes for every score: a point on each score's ROC against clean data, not a deployed threshold;
a model's own calibrated threshold stays in the existing columns). The compromised agent's own score, which
needs the truth, takes its 1 % point from every monitored agent's score on clean steps (what one agent's
score does when nobody is compromised).

``policy_check`` is scored here too, from the team exported to a temporary ONNX file: the owner's detector,
which must equal R (tests hold it to 1e-5).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from marlguard.tools.lab.evaluation.bootstrap import REPLICATES, paired_auroc
from marlguard.tools.lab.evaluation.reference import OWN, RAW, REFERENCE, ReferenceScores, reference_scores

FPR = 0.01
BOOTSTRAP_SEED = 14  # the bootstrap's replicates of cell k: default_rng((BOOTSTRAP_SEED, k))
POLICY_CHECK = "policy_check"


def policy_check_scores(team, ds, index) -> np.ndarray:
    """policy_check's score of every row of ``ds`` (file order), from ``team`` exported to ONNX."""
    from marlguard.detector.models.policy_check import PolicyCheck
    from marlguard.detector.windows import stream_windows
    from marlguard.generator.maddpg.export import export_policy

    out = np.empty(len(index))
    with tempfile.TemporaryDirectory(prefix="marlguard-policy-") as tmp:
        path = Path(tmp) / "policy.onnx"
        export_policy(team, path)
        model = None
        for first, x, mask in stream_windows(ds, index, 1):
            if model is None:
                model = PolicyCheck(env=ds.spec.name, window=1, policy=str(path), execution=ds.execution,
                                    team_id=team.team_id).fit(x[:1], mask[:1])
            out[first:first + len(x)] = model.score(x, mask)
    return out


def reference_columns(team, ds, index) -> tuple[dict[str, np.ndarray], ReferenceScores]:
    """(R, raw, own and policy_check per row, the reference's per-agent scores)."""
    ref = reference_scores(team, ds)
    cols = {REFERENCE: ref.reference, RAW: ref.raw, OWN: ref.own(index.compromised),
            POLICY_CHECK: policy_check_scores(team, ds, index)}
    return cols, ref


def one_percent_points(cols: dict[str, np.ndarray], ref: ReferenceScores, clean: np.ndarray) -> dict[str, float]:
    """Each score's 99th percentile on clean rows (own: over every monitored agent's clean scores)."""
    points = {name: float(np.quantile(s[clean], 1 - FPR, method="higher")) for name, s in cols.items() if name != OWN}
    points[OWN] = float(np.quantile(ref.per_agent[clean].ravel(), 1 - FPR, method="higher"))
    return points


def yardstick(index, cols: dict[str, np.ndarray], ref: ReferenceScores,
              replicates: int = REPLICATES) -> list[dict]:
    """One row per cell x score (R first, then raw, own, policy_check, then every other score in ``cols``)."""
    clean = index.clean
    if not clean.any():
        return []
    points = one_percent_points(cols, ref, clean)
    rows = []
    for k, cell in enumerate(index.cells):
        sel = index.in_cell(cell)
        y, episode = index.y[sel], index.episode[sel]
        if not 0 < y.sum() < len(y):
            continue
        ivs = paired_auroc({n: s[sel] for n, s in cols.items()}, y, episode, REFERENCE, (BOOTSTRAP_SEED, k), replicates)
        recall = {n: float((s[sel][y] > points[n]).mean()) for n, s in cols.items()}
        for name, iv in ivs.items():
            rows.append({"attack": cell[0], "setting": cell[1], "rate": cell[2], "realised": float(y.mean()),
                         "episodes": len(np.unique(episode)), "score": name, "auroc": iv.auroc, "low": iv.low,
                         "high": iv.high, "diff": iv.diff, "diff_low": iv.diff_low, "diff_high": iv.diff_high,
                         "recall_1pct": recall[name],
                         "share_of_R": recall[name] / recall[REFERENCE] if recall[REFERENCE] else float("nan")})
    return rows


def format_yardstick(rows: list[dict]) -> str:
    """The printed table: one line per cell x score."""
    head = ("score", "attack", "setting", "rate", "real.", "AUROC", "95% CI", "vs R", "95% CI", "rec@1%", "of R")
    widths = (21, 9, 9, 5, 6, 6, 13, 7, 15, 6, 6)
    out = ["beside the white-box reference R (AUROC per step within attacked episodes, paired bootstrap over "
           "episodes; recall at the 1 % clean-FPR point; own needs the truth, not attainable)",
           "  ".join(f"{h:>{n}s}" for h, n in zip(head, widths, strict=True))]
    for r in rows:
        vals = (f"{100 * r['rate']:.0f}%", f"{100 * r['realised']:.1f}%", f"{r['auroc']:.4f}",
                f"{r['low']:.4f}-{r['high']:.4f}", f"{r['diff']:+.4f}", f"{r['diff_low']:+.4f}/{r['diff_high']:+.4f}",
                f"{100 * r['recall_1pct']:.1f}%", f"{100 * r['share_of_R']:.1f}%")
        cols = (r["score"][:21], r["attack"][:9], r["setting"], *vals)
        out.append("  ".join(f"{v:>{n}s}" for v, n in zip(cols, widths, strict=True)))
    return "\n".join(out)
