"""The PNG plots of `marlguard sweep`, drawn from its rows (in memory or read back from sweep.csv):

    fig4_ENV_SETTING.png   team return vs realised attack rate, one line per attack, 95 % CI error bars
                           (1.96 sd / sqrt(n) of the mean return), the clean return at rate 0 and the
                           random team as a floor (the paper's Fig. 4)
    table1_ENV.png         the paper's Table 1 metric vs realised rate, ours (solid) and the paper's
                           (dashed, hollow markers at its nominal rates), one panel per setting

Regenerate the plots of a finished sweep without rerunning it:
    python -m marlguard.tools.commands.sweep_plots DIR/sweep.csv [--out DIR]
"""

from __future__ import annotations

import textwrap
from pathlib import Path

from matplotlib.figure import Figure

from marlguard.generator.attacks import ATTACKS
from marlguard.tools.lab.paper import PAPER_TABLE1

PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
           "tab:cyan", "tab:gray")


def attack_colours() -> dict[str, str]:
    """Every registered attack's plot colour: its class's ``colour``, else the next palette colour no
    other attack uses (by registry order)."""
    own = {name: cls.colour for name, cls in ATTACKS.items() if not cls.clean}
    free = iter([c for c in PALETTE if c not in own.values()])
    return {name: colour or next(free, "tab:gray") for name, colour in own.items()}
LABELS = {"occupied_landmarks": "occupied landmarks per step", "coop_dist": "coop_dist (good agent to target)"}


def _ok(rows: list[dict], env: str, setting: str | None = None) -> list[dict]:
    return [r for r in rows if r["env"] == env and r["status"] == "ok" and (setting is None or r["setting"] == setting)]


def _curves(rows: list[dict], env: str, setting: str) -> dict[str, list[dict]]:
    """attack -> its cells sorted by realised rate, starting from the clean team at rate 0."""
    clean = next(r for r in _ok(rows, env) if r["attack"] == "none")
    out: dict[str, list[dict]] = {}
    for r in _ok(rows, env, setting):
        out.setdefault(r["attack"], []).append(r)
    for cells in out.values():
        if not any(c["rate"] == 0.0 for c in cells):
            cells.append(clean)
        cells.sort(key=lambda c: c["realised_rate"])
    return out


def fig4(rows: list[dict], env: str, setting: str, path: Path) -> Path:
    fig = Figure(figsize=(6.4, 4.4), dpi=110)
    ax = fig.add_subplot()
    colours = attack_colours()
    for attack, cells in _curves(rows, env, setting).items():
        ax.errorbar([100 * c["realised_rate"] for c in cells], [c["team_return"] for c in cells],
                    yerr=[c["return_ci95"] for c in cells], marker="o", ms=4, capsize=3,
                    color=colours.get(attack), label=attack)
    floor = next((r for r in _ok(rows, env) if r["attack"] == "random-team"), None)
    if floor:
        ax.axhline(floor["team_return"], color="grey", ls="--", lw=1, label="random team")
    n = int(next(r["episodes"] for r in _ok(rows, env)))
    ax.set(xlabel="attack rate, realised (%)", ylabel="team return (mean episode reward)", xlim=(-3, 103),
           title=f"{env}, {setting}-box: team return vs attack rate ({n} episodes per point)")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path)
    return path


def table1(rows: list[dict], env: str, path: Path) -> Path:
    settings = [s for s in ("white", "black") if any(r["env"] == env and r["setting"] == s for r in rows)]
    settings = settings or ["white"]
    fig = Figure(figsize=(5.2 * len(settings), 4.2), dpi=110)
    axes = fig.subplots(1, len(settings), squeeze=False)[0]
    metric = next(r["table1_metric"] for r in rows if r["env"] == env)
    colours = attack_colours()
    for ax, setting in zip(axes, settings, strict=True):
        for attack, cells in _curves(rows, env, setting).items():
            ax.plot([100 * c["realised_rate"] for c in cells], [c["table1_value"] for c in cells], marker="o", ms=4,
                    color=colours.get(attack), label=f"{attack} (ours)")
        for attack, by_rate in PAPER_TABLE1.get((env, setting), {}).items():
            ax.plot([100 * r for r in by_rate], list(by_rate.values()), ls="--", marker="s", ms=5, mfc="none",
                    color=colours.get(attack), label=f"{attack} (paper)")
        if not _ok(rows, env, setting):
            why = next((r["note"] for r in rows if r["env"] == env and r["setting"] == setting), "no cells")
            ax.text(0.5, 0.5, "ours: not run\n" + textwrap.fill(why, 60), transform=ax.transAxes, ha="center", va="center",
                    fontsize=7, color="grey")
        ax.set(xlabel="attack rate (%)", ylabel=LABELS.get(metric, metric), title=f"{env}, {setting}-box (Table 1)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_all(rows: list[dict], out: Path) -> list[Path]:
    """Every figure the rows allow: a Fig. 4 per env and setting that ran, a Table 1 plot per env."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for env in dict.fromkeys(r["env"] for r in rows):
        for setting in ("white", "black"):
            if _ok(rows, env, setting):
                paths.append(fig4(rows, env, setting, out / f"fig4_{env}_{setting}.png"))
        paths.append(table1(rows, env, out / f"table1_{env}.png"))
    return paths
