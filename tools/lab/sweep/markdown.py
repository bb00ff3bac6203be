"""The markdown tables of generator/RESULTS.md, from a sweep.csv alone (what the results document quotes).

    drops        per env x setting: every cell's realised rate, team return, drop % (paired 95 % CI), normalised
                 drop, Table 1 metric and the adversary's distance
    table1       per env x setting: the Table 1 metric at the paper's rates, ours [paper's]
    gap          per env: black-box minus white-box drop for every attack both settings ran, at rates >= 25 %,
                 with the 10-point criterion of the threat-model issue

The gap's interval is sqrt(ci_white^2 + ci_black^2) from the two cells' own paired intervals: the cells share
their episodes (paired seeds), and the two drops are positively correlated across episodes, so the interval of
their paired difference is narrower than this one; it is the conservative figure the CSV allows.
"""

from __future__ import annotations

import math

from marlguard.tools.lab.paper import PAPER_DROP, PAPER_TABLE1, TABLE1_RATES
from marlguard.tools.lab.sweep.report import best_at_full_rate

GAP_POINTS = 10.0  # the threat-model issue's "black-box within 10 percentage points of white-box drop"


def _f(x, fmt: str = ".3f") -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _rate(r: dict) -> str:
    """Requested rate as the tables print it; a cell at an attack's highest reachable rate says '(max)'."""
    text = f"{r['rate']:.3g}"
    return text if r["rate"] in TABLE1_RATES else f"{r['rate']:.2f} (max)"


def _cells(rows: list[dict], env: str, setting: str) -> list[dict]:
    """The env's clean row, then the setting's cells that ran, in CSV order (rate 0 rows left out)."""
    clean = [r for r in rows if r["env"] == env and r["attack"] == "none"]
    ran = [r for r in rows if r["env"] == env and r["setting"] == setting and r["status"] == "ok" and r["rate"] > 0]
    return clean + ran


def drops(rows: list[dict], env: str, setting: str) -> list[str]:
    out = ["| env | attack | rate | realised | team return | drop % | normalised | Table 1 metric | adv. dist |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in _cells(rows, env, setting):
        attack = "clean" if r["attack"] == "none" else r["attack"]
        drop = "0" if attack == "clean" else f"{r['drop_pct']:.1f} ± {r['drop_ci95']:.1f}"
        out.append(f"| {env} | {attack} | {_rate(r)} | {_f(r['realised_rate'])} | {r['team_return']:.2f} ± "
                   f"{r['return_ci95']:.2f} | {drop} | {_f(r['normalised_drop'])} | {_f(r['table1_value'])} | "
                   f"{_f(r['adversary_dist'])} |")
    return out


def table1(rows: list[dict], env: str, setting: str) -> list[str]:
    """Rates x the paper's attacks: ours [paper], each with its change from its own clean team in brackets
    (the clean teams differ, so the change is what compares); '-' where the cell did not run."""
    paper = PAPER_TABLE1.get((env, setting), {})
    attacks = list(paper) or sorted({r["attack"] for r in _cells(rows, env, setting)} - {"none"})
    metric = next((r["table1_metric"] for r in rows if r["env"] == env), "")
    clean = _find(rows, env, "none", "none", 0.0)
    out = [f"| {metric} | " + " | ".join(attacks) + " |", "|---" * (len(attacks) + 1) + "|"]
    for rate in TABLE1_RATES:
        cells = []
        for a in attacks:
            r = clean if rate == 0 else _find(rows, env, a, setting, rate)
            p, p0 = paper.get(a, {}).get(rate), paper.get(a, {}).get(0.0)
            ours = "-" if r is None else _with_change(r["table1_value"], clean["table1_value"] if clean else None)
            cells.append(ours + (f" [{_with_change(p, p0)}]" if p is not None else ""))
        out.append(f"| {rate:g} | " + " | ".join(cells) + " |")
    return out


def _with_change(value: float | None, clean: float | None) -> str:
    if value is None:
        return "-"
    if not clean or value == clean:
        return f"{value:.3f}"
    return f"{value:.3f} ({(value - clean) / clean * 100:+.0f} %)"


def _find(rows: list[dict], env: str, attack: str, setting: str, rate: float) -> dict | None:
    return next((r for r in rows if r["env"] == env and r["attack"] == attack and r["setting"] == setting
                 and r["rate"] == rate and r["status"] == "ok"), None)


def gap(rows: list[dict], env: str) -> list[str]:
    out = ["| env | attack | rate | white drop % | black drop % | black − white | within 10 points |",
           "|---|---|---|---|---|---|---|"]
    attacks = dict.fromkeys(r["attack"] for r in rows if r["env"] == env and r["setting"] == "black")
    for a in attacks:
        for rate in (x for x in TABLE1_RATES if x >= 0.25):
            w, b = _find(rows, env, a, "white", rate), _find(rows, env, a, "black", rate)
            if w is None or b is None:
                continue
            diff, ci = b["drop_pct"] - w["drop_pct"], math.hypot(w["drop_ci95"], b["drop_ci95"])
            verdict = "yes" if diff >= -GAP_POINTS else "no"
            out.append(f"| {env} | {a} | {rate:g} | {w['drop_pct']:.1f} | {b['drop_pct']:.1f} | {diff:+.1f} ± "
                       f"{ci:.1f} | {verdict} |")
    return out


def strongest(rows: list[dict], env: str, setting: str) -> str:
    """'attack drop ± ci (paper P): reached / short' for the largest drop at rate 1."""
    best = best_at_full_rate(rows, env, setting)
    if best is None:
        return f"{env} {setting}-box: no cell at rate 1"
    target = PAPER_DROP.get((env, setting))
    verdict = "" if target is None else f" (paper {target:.1f} %: {'reached' if best['drop_pct'] >= target else 'short'})"
    return f"{env} {setting}-box: {best['attack']} {best['drop_pct']:.1f} ± {best['drop_ci95']:.1f} %{verdict}"


def document(rows: list[dict]) -> str:
    """Every table above for every env of the CSV, as one markdown text."""
    parts = []
    for env in dict.fromkeys(r["env"] for r in rows):
        for setting in ("white", "black"):
            parts += [f"### {env}, {setting}-box", "", *drops(rows, env, setting), "",
                      f"Table 1 ({setting}-box), ours [paper]:", "", *table1(rows, env, setting), "",
                      "Strongest at 100 %: " + strongest(rows, env, setting), ""]
        parts += [f"### {env}: black-box against white-box", "", *gap(rows, env), ""]
    return "\n".join(parts)
