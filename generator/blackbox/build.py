"""The black-box attacker's models end to end: reconnaissance episodes of the team, the models fitted on all
but the last ``held_out`` of them, their held-out figures, saved with how they were made."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from marlguard.generator.blackbox.evaluate import heldout_figures
from marlguard.generator.blackbox.fit import FitConfig, fit
from marlguard.generator.blackbox.recon import collect
from marlguard.generator.blackbox.store import save
from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.errors import UsageError


@dataclass
class ReconJob:
    """One `marlguard recon` run: ``episodes`` reconnaissance episodes to fit on and ``held_out`` more to
    measure on (both from the reconnaissance seed range), the fit settings, and where the models go."""

    out: str | Path
    episodes: int = 20_000
    held_out: int = 1000
    fit: FitConfig | None = None  # None: FitConfig's defaults
    command: str = ""  # how the run was started, for the manifest
    execution: str = DEFAULT_EXECUTION  # how the team executes while the attacker watches


def reconnoitre(team, job: ReconJob) -> dict:
    """Collects, fits, measures and saves; returns the saved manifest (its ``heldout`` figures included)."""
    if job.episodes < 1 or job.held_out < 1:
        raise UsageError("--episodes and --held-out must be at least 1")
    cfg = job.fit or FitConfig()
    t0 = time.perf_counter()
    train, held = collect(team, job.episodes + job.held_out, execution=job.execution).split(job.held_out)
    models = fit(train, cfg)
    wall = time.perf_counter() - t0
    figures = heldout_figures(models, held, team)
    return save(models, job.out, {"command": job.command, "seed": cfg.seed, "episodes": job.episodes,
                                  "held_out_episodes": job.held_out, "seed_range": "reconnaissance",
                                  "wall_time_s": round(wall, 1), "heldout": figures})
