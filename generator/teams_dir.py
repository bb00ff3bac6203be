"""Where the shipped teams live: ``generator/teams/<env>/team.pt`` with its ``manifest.json``."""

from __future__ import annotations

from pathlib import Path

TEAMS_DIR = Path(__file__).resolve().parent / "teams"


def shipped_team_path(env: str) -> Path:
    return TEAMS_DIR / env / "team.pt"
