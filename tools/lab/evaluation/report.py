"""The markdown report of `marlguard evaluate`: our Table 3 beside the paper's (tools/lab/paper.py) with the
operating points at 1 % and 20 % clean FPR, then every metric per cell, the sequential detector, what is new
in each attack and the white-box reference.

Every cell is labelled by its requested rate and shows its realised rate (overridden steps / steps).
"""

from __future__ import annotations

import math

from marlguard.tools.lab.paper import PAPER_TABLE3


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def _ci(x, ci) -> str:
    return _pct(x) if _pct(x) == "-" else f"{_pct(x)} [{_pct(ci[0])}, {_pct(ci[1])}]"


def _share(a: dict | None) -> str:
    """An attribution {"value", "count"}: the share (count), or "n=count" when too few to report."""
    if not a:
        return "-"
    return f"n={a['count']}" if _pct(a["value"]) == "-" else f"{_pct(a['value'])} ({a['count']})"


def _pr(p, r) -> str:
    return f"{_pct(p)} \\| {_pct(r)}"


def _paper(paper) -> str:
    return f"({paper[0]:g} \\| {paper[1]:g})" if paper else "-"


def _test_fpr(at: dict) -> str:
    """What the operating points' thresholds flag of the clean test steps (the same for every cell)."""
    if not at:
        return ""
    points = next(iter(at.values()))
    return ", flagging " + " / ".join(f"{_pct(p['fpr_clean_test'])} %" for p in points.values()) + " of clean test steps"


def table3(env: str, rows: list[dict], model: str, points: list[dict] | None = None) -> list[str]:
    """Per setting: each attack x rate with its realised rate, ours (precision | recall at the set's threshold),
    recall at 1 % and precision | recall at 20 % clean FPR (thresholds from validation), and the paper's."""
    out = []
    mine = [r for r in rows if r["model"] == model]
    at = {(p["attack"], p["setting"], p["rate"]): p["points"] for p in points or [] if p["model"] == model}
    for setting in ("white", "black"):
        cells = sorted((r for r in mine if r["setting"] == setting), key=lambda r: (r["attack"], r["rate"]))
        if not cells:
            continue
        out += [f"**{setting}-box** ({model}; precision % \\| recall % per step; operating points from clean "
                f"validation episodes{_test_fpr(at)}; the paper's Table 3 last)", "",
                "| attack | rate | realised % | what is new | ours | recall @1 % FPR | @20 % FPR | paper |",
                "|---|---|---|---|---|---|---|---|"]
        for r in cells:
            op = at.get((r["attack"], setting, r["rate"]), {})
            one, twenty = op.get("1%"), op.get("20%")
            paper = PAPER_TABLE3.get((env, setting), {}).get(r["attack"], {}).get(r["rate"])
            out.append(f"| {r['attack']} | {100 * r['rate']:.0f}% | {_pct(r['realised_rate'])} | {r.get('new', '')} | "
                       f"{_pr(r['precision'], r['recall'])} | {_pct(one['recall']) if one else '-'} | "
                       f"{_pr(twenty['precision'], twenty['recall']) if twenty else '-'} | "
                       f"{_paper(paper)} |")
        out.append("")
    return out


def metrics_table(rows: list[dict]) -> list[str]:
    head = ["model", "attack", "setting", "rate", "realised %", "AUROC", "AUPRC", "FPR clean %", "FPR attacked %",
            "episodes detected %", "median delay", "false alarms", "attribution % (n)"]
    out = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for r in rows:
        out.append(f"| {r['model']} | {r['attack']} | {r['setting']} | {100 * r['rate']:.0f}% | "
                   f"{_pct(r['realised_rate'])} | {r['auroc']:.3f} | {r['auprc']:.3f} | {_pct(r['fpr_clean'])} | "
                   f"{_pct(r['fpr_attacked'])} | {_pct(r['episode_detection'])} | {r['median_delay']:.1f} | "
                   f"{r['false_alarm_count']} ({_pct(r['false_alarm_episodes'])} %) | {_share(r.get('attribution'))} |")
    return out


def sequential_table(rows: list[dict]) -> list[str]:
    out = ["| detector | attack | setting | rate | realised % | episodes | detected % [95 % CI] | median delay | "
           "false alarms [95 % CI] | attribution % (n) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['model']} | {r['attack']} | {r['setting']} | {100 * r['rate']:.0f}% | "
                   f"{_pct(r['realised_rate'])} | {r['episodes']} | {_ci(r['detected'], r['detected_ci95'])} | "
                   f"{r['median_delay']:.1f} | {r['false_alarm_n']}: {_ci(r['false_alarms'], r['false_alarm_ci95'])} | "
                   f"{_share(r.get('attribution'))} |")
    if rows:
        r = rows[0]
        out += ["", f"Clean test episodes alarmed: {r['clean_alarms']} of {r['clean_episodes']}, "
                f"{_ci(r['clean_flagged'], r['clean_ci95'])} % (Wilson 95 %)."]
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


def reference_pivot(rows: list[dict]) -> list[str]:
    """One row per cell, one AUROC column per score (the reference rows' order): what the long table says, at a
    glance; bold where a score is within 0.01 of R on the same steps (its paired difference >= -0.01)."""
    scores = list(dict.fromkeys(r["score"] for r in rows))
    cells: dict[tuple, dict] = {}
    for r in rows:
        cells.setdefault((r["attack"], r["setting"], r["rate"], r["realised"]), {})[r["score"]] = r
    out = ["AUROC per step within attacked episodes (CIs in the table below); **bold**: within 0.01 of R "
           "(paired difference >= -0.01); \\* needs the truth, not attainable.", "",
           "| attack | setting | rate | realised | " + " | ".join(s.replace("own (needs the truth)", "own*")
                                                           for s in scores) + " |",
           "|---|---|---|---|" + "---|" * len(scores)]
    for (attack, setting, rate, realised), by in sorted(cells.items()):
        vals = []
        for s in scores:
            r = by.get(s)
            text = "-" if r is None else f"{r['auroc']:.3f}"
            vals.append(f"**{text}**" if r is not None and s != "R" and r["diff"] >= -0.01 else text)
        out.append(f"| {attack} | {setting} | {100 * rate:.0f}% | {100 * realised:.1f}% | " + " | ".join(vals) + " |")
    return out


def markdown(env: str, result: dict) -> str:
    from marlguard.tools.lab.evaluation.novelty import novelty_markdown

    rows = result["steps"]
    lines = [f"# Detection on {env}: model set {result['model_set']} (team {result['team_id'][:12]})", ""]
    val = result.get("validation")
    if val:
        lines += [f"Operating points: thresholds from {val['episodes']} clean validation episodes ({val['steps']} "
                  f"steps, {val['seed_range']} seeds from {val['first_seed']}).", ""]
    for model in dict.fromkeys(r["model"] for r in rows):
        lines += table3(env, rows, model, result.get("operating_points"))
    lines += ["## Every metric per cell", ""] + metrics_table(rows) + ["", "## Sequential detector", ""]
    lines += sequential_table(result["sequential"])
    if result.get("novelty"):
        lines += ["", "## What is new in each attack", ""] + novelty_markdown(result["novelty"], result["execution"])
    if result.get("reference"):
        lines += ["", "## Beside the white-box reference R", ""] + reference_pivot(result["reference"])
        lines += [""] + reference_table(result["reference"])
    if result["skipped"]:
        lines += ["", "## Cells not run", ""] + [f"- {s['attack']}/{s['setting']} at {100 * s['rate']:.0f}%: {s['why']}"
                                                  for s in result["skipped"]]
    return "\n".join(lines) + "\n"
