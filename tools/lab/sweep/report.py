"""The printed summary of `marlguard sweep`: the paper's Table 1 metric, ours beside the paper's, the strongest
attack at rate 1 against the paper's reward-drop figures (both in tools/lab/paper.py), and every cell that
did not run and why.
"""

from __future__ import annotations

import math
from collections import defaultdict

from marlguard.tools.lab.paper import PAPER_DROP, PAPER_TABLE1


def _num(x, fmt: str = ".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def table1(rows: list[dict], env: str, setting: str) -> list[str]:
    """Requested rate x attack: our Table 1 metric with the paper's in brackets ("unreach." where the
    attack's table cannot reach the rate, "-" where the cell did not run)."""
    mine = [r for r in rows if r["env"] == env and r["setting"] == setting]
    attacks = list(dict.fromkeys(r["attack"] for r in mine))
    if not any(r["status"] == "ok" for r in mine):
        return []
    paper = PAPER_TABLE1.get((env, setting), {})
    metric = mine[0]["table1_metric"]
    out = [f"{env} {setting}-box: {metric}, ours [paper Table 1]",
           f"{'rate':>6}  " + "".join(f"{a:>18}" for a in attacks)]
    for rate in sorted({r["rate"] for r in mine}):
        cells = []
        for a in attacks:
            r = next((x for x in mine if x["attack"] == a and x["rate"] == rate), None)
            text = "-" if r is None else ("unreach." if r["status"] == "rate unreachable" else _num(r.get("table1_value")))
            p = paper.get(a, {}).get(rate)
            cells.append(f"{text}{f' [{p:.3f}]' if p is not None else ''}")
        out.append(f"{rate:>6.3g}  " + "".join(f"{c:>18}" for c in cells))
    return out


def best_at_full_rate(rows: list[dict], env: str, setting: str) -> dict | None:
    """The row of the attack with the largest drop at rate 1 among the cells that ran (None: none ran)."""
    full = [r for r in rows if r["env"] == env and r["setting"] == setting and r["rate"] == 1.0 and r["status"] == "ok"]
    return max(full, key=lambda r: r["drop_pct"]) if full else None


def strongest(rows: list[dict], env: str, setting: str) -> str | None:
    """The attack with the largest drop at rate 1 (among cells that ran), against the paper's figure."""
    best = best_at_full_rate(rows, env, setting)
    if best is None:
        return None
    target = PAPER_DROP.get((env, setting))
    verdict = "" if target is None else (f" vs the paper's {target:.1f} %: "
                                         + ("reached" if best["drop_pct"] >= target else "short"))
    return (f"strongest at 100 % in {env} {setting}-box: {best['attack']} drop {best['drop_pct']:.1f} % "
            f"+- {best['drop_ci95']:.1f} (normalised {best['normalised_drop']:.3f}){verdict}")


def skipped(rows: list[dict]) -> list[str]:
    """Cells that did not run, grouped by reason ('not run: ENV SETTING-box, STATUS (n cells: ...): why');
    a refused setting is one group, any other refusal one group per attack (its table says why)."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        if r["status"] != "ok":
            per_attack = r["attack"] if r["status"] != "setting unavailable" else ""
            groups[(r["env"], r["setting"], r["status"], per_attack)].append(r)
    out = []
    for (env, setting, status, _), cells in groups.items():
        which = ", ".join(f"{c['attack']}@{c['rate']:g}" for c in cells)
        out.append(f"not run: {env} {setting}-box, {status} ({len(cells)} cells: {which}): {cells[0]['note']}")
    return out


def summary(rows: list[dict]) -> str:
    lines = []
    for env in dict.fromkeys(r["env"] for r in rows):
        for setting in ("white", "black"):
            block = table1(rows, env, setting)
            lines += block + ([""] if block else [])
            best = strongest(rows, env, setting)
            if best:
                lines += [best, ""]
    return "\n".join(lines + skipped(rows))
