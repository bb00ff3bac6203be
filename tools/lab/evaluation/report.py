"""The markdown report of `marlguard evaluate`: our Table 3 beside the paper's (tools/lab/paper.py), then every metric
per cell.
"""

from __future__ import annotations

import math

from marlguard.tools.lab.paper import PAPER_TABLE3


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def table3(env: str, rows: list[dict], model: str) -> list[str]:
    """Ours (precision | recall) with the paper's in brackets, one block per setting."""
    out = []
    mine = [r for r in rows if r["model"] == model]
    for setting in ("white", "black"):
        attacks = sorted({r["attack"] for r in mine if r["setting"] == setting})
        if not attacks:
            continue
        out += [f"**{setting}-box** ({model}: precision % \\| recall %, the paper's in brackets)", "",
                "| rate | " + " | ".join(attacks) + " |", "|---" * (len(attacks) + 1) + "|"]
        for rate in sorted({r["rate"] for r in mine if r["setting"] == setting}):
            cells = []
            for attack in attacks:
                hit = [r for r in mine if (r["setting"], r["attack"], r["rate"]) == (setting, attack, rate)]
                paper = PAPER_TABLE3.get((env, setting), {}).get(attack, {}).get(rate)
                ours = f"{_pct(hit[0]['precision'])} \\| {_pct(hit[0]['recall'])}" if hit else "not run"
                cells.append(ours + (f" ({paper[0]:g} \\| {paper[1]:g})" if paper else ""))
            out.append(f"| {100 * rate:.0f}% | " + " | ".join(cells) + " |")
        out.append("")
    return out


def metrics_table(rows: list[dict]) -> list[str]:
    head = ["model", "attack", "setting", "rate", "AUROC", "AUPRC", "FPR clean %", "FPR attacked %", "episodes detected %",
            "median delay", "attribution %"]
    out = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for r in rows:
        out.append(f"| {r['model']} | {r['attack']} | {r['setting']} | {100 * r['rate']:.0f}% | {r['auroc']:.3f} | "
                   f"{r['auprc']:.3f} | {_pct(r['fpr_clean'])} | {_pct(r['fpr_attacked'])} | "
                   f"{_pct(r['episode_detection'])} | {r['median_delay']:.1f} | {_pct(r.get('attribution'))} |")
    return out


def sequential_table(rows: list[dict]) -> list[str]:
    out = ["| detector | attack | setting | rate | episodes | detected % | median delay | early alarm % | clean flagged % |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['model']} | {r['attack']} | {r['setting']} | {100 * r['rate']:.0f}% | {r['episodes']} | "
                   f"{_pct(r['detected'])} | {r['median_delay']:.1f} | {_pct(r['false_alarms'])} | {_pct(r['clean_flagged'])} |")
    return out


def reference_table(rows: list[dict]) -> list[str]:
    """Every score beside R per cell: AUROC [95 % CI], the difference from R [CI], recall at 1 % clean FPR and
    its share of R's."""
    out = ["AUROC per step within attacked episodes, paired bootstrap 95 % CI over episodes; recall at each "
           "score's 1 % clean-FPR point and its share of R's; \"own\" needs the truth, not attainable.", "",
           "| score | attack | setting | rate | realised | AUROC [95 % CI] | vs R [95 % CI] | recall @1 % | of R's |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['score']} | {r['attack']} | {r['setting']} | {100 * r['rate']:.0f}% | "
                   f"{100 * r['realised']:.1f}% | {r['auroc']:.4f} [{r['low']:.4f}, {r['high']:.4f}] | "
                   f"{r['diff']:+.4f} [{r['diff_low']:+.4f}, {r['diff_high']:+.4f}] | {_pct(r['recall_1pct'])} | "
                   f"{_pct(r['share_of_R'])} |")
    return out


def markdown(env: str, result: dict) -> str:
    rows = result["steps"]
    lines = [f"# Detection on {env}: model set {result['model_set']} (team {result['team_id'][:12]})", ""]
    for model in dict.fromkeys(r["model"] for r in rows):
        lines += table3(env, rows, model)
    lines += ["## Every metric per cell", ""] + metrics_table(rows) + ["", "## Sequential detector", ""]
    lines += sequential_table(result["sequential"])
    if result.get("reference"):
        lines += ["", "## Beside the white-box reference R", ""] + reference_table(result["reference"])
    if result["skipped"]:
        lines += ["", "## Cells not run", ""] + [f"- {s['attack']}/{s['setting']} at {100 * s['rate']:.0f}%: {s['why']}"
                                                  for s in result["skipped"]]
    return "\n".join(lines) + "\n"
