"""The shipped teams' clean metrics (README's "Shipped teams" table), measured again beside what their
manifests recorded: the same evaluation as at the end of training (generator/rollout/evaluate.py, episodes
0 .. n-1 of the ``team_evaluation`` seed range), so with n = 1000 the figures must match exactly. The
manifests' figures are for soft execution; under sampled execution nothing is compared."""

from __future__ import annotations

import json
from pathlib import Path

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION

HEADLINE = {"spread": ("occupied_landmarks", "occupied landmarks per step", 1.611),
            "deception": ("coop_dist", "coop_dist", 0.163)}  # the metric and the paper's figure


def clean_metrics(envs: tuple[str, ...], episodes: int, execution: str = DEFAULT_EXECUTION) -> dict[str, dict]:
    """env -> {team_id, episodes, metrics (measured now under ``execution``), manifest (recorded at training,
    soft), equal (None under sampled execution)}."""
    from marlguard.generator.maddpg.team import load_shipped
    from marlguard.generator.rollout.evaluate import evaluate, policy_of

    out = {}
    for env in envs:
        team = load_shipped(env)
        measured = evaluate(policy_of(team, execution), env, episodes, "team_evaluation", execution=execution)
        recorded = team.manifest.get("metrics", {})
        out[env] = {"team_id": team.team_id, "episodes": episodes, "metrics": measured, "manifest": recorded,
                    "equal": measured == recorded if execution == "soft" else None}
        if execution != "soft":
            out[env]["execution"] = execution
    return out


def markdown(teams: dict[str, dict]) -> str:
    lines = ["| env | team | clean metric | measured | manifest | paper | episodes |", "|---|---|---|---|---|---|---|"]
    for env, t in teams.items():
        key, label, paper = HEADLINE[env]
        recorded = t["manifest"].get(key)
        lines.append(f"| {env} | `{t['team_id'][:12]}` | {label} | {t['metrics'][key]:.3f} | "
                     f"{'-' if recorded is None else f'{recorded:.3f}'} | {paper} | {t['episodes']} |")
    return "\n".join(lines) + "\n"


def write_team_metrics(envs: tuple[str, ...], episodes: int, out: Path, execution: str = DEFAULT_EXECUTION) -> list[Path]:
    """teams.json and teams.md into ``out``."""
    teams = clean_metrics(envs, episodes, execution)
    out.mkdir(parents=True, exist_ok=True)
    (out / "teams.json").write_text(json.dumps(teams, indent=1) + "\n")
    (out / "teams.md").write_text(markdown(teams))
    return [out / "teams.json", out / "teams.md"]
