"""Where the shipped model sets live: ``detector/model_sets/<env>/``."""

from __future__ import annotations

from pathlib import Path

MODEL_SETS_DIR = Path(__file__).resolve().parent.parent / "model_sets"


def shipped_model_set_dir(env: str) -> Path:
    return MODEL_SETS_DIR / env
