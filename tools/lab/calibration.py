"""Building the closed-loop rate -> threshold tables of the thresholded attacks, one JSON per env x attack x
setting x compromised agent, with their manifest.json (per file its sha256, team id, seeds and command).

Each table comes from generator/attacks/calibrate_loop.py on the ``attack_calibration`` seed range, for the
shipped team of its environment or the given one; black-box tables use the attacker's learned models. The
tables go to the job's folder: the shipped ones (generator/attacks/calibrations/<mode>/, one folder per
execution mode) change only when that folder is named (`make refresh-shipped`).
"""

from __future__ import annotations

import logging
import shlex
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from marlguard.generator.rollout.execution import DEFAULT_EXECUTION
from marlguard.streams.errors import MarlguardError, UsageError

logger = logging.getLogger(__name__)

DEFAULT_OUT = Path("out") / "calibrations"  # under the working directory


@dataclass
class CalibrationJob:
    """The tables to build: every env x attack x setting. ``team`` None: the shipped team of each env;
    ``blackbox`` None: the shipped black-box models; ``compromised`` None: each attack's default agent;
    ``episodes`` per closed-loop run; ``execution`` the mode the closed loops run under (and the tables
    are made for)."""

    attacks: tuple[str, ...]
    out: str | Path = DEFAULT_OUT
    envs: tuple[str, ...] = ("spread", "deception")
    settings: tuple[str, ...] = ("white",)
    compromised: int | None = None
    team: str | None = None
    blackbox: str | None = None
    episodes: int = 5000
    execution: str = DEFAULT_EXECUTION


def calibrate_tables(job: CalibrationJob, log: Callable[[str], None] = logger.info) -> list[Path]:
    """Builds and saves every table of ``job`` (``log`` gets each search step); returns their paths.
    UsageError: no such team, black-box models that do not fit it."""
    from marlguard.generator.attacks.calibrate_loop import CalibrationConfig, calibrate

    out, cfg, paths = Path(job.out), CalibrationConfig(episodes=job.episodes, execution=job.execution), []
    for env in job.envs:
        team, replica = _ground(job, env)
        for name in job.attacks:
            for setting in job.settings:
                t0 = time.perf_counter()
                table = calibrate(team, _maker(name, setting, job.compromised, replica), cfg, log)
                table.manifest["command"] = "python -m marlguard.tools.commands.calibrate " + shlex.join(
                    ["--env", env, "--attack", name, "--setting", setting, "--episodes", str(job.episodes),
                     "--execution", job.execution, "--out", str(out)]
                    + (["--blackbox", str(job.blackbox)] if setting == "black" and job.blackbox else []))
                path = table.save(out)  # the table and its manifest entry (sha256, team, seeds, command)
                log(f"wrote {path} ({time.perf_counter() - t0:.1f} s)")
                paths.append(path)
    return paths


def _ground(job: CalibrationJob, env: str):
    """(the team of ``env``, the black-box models when a black-box table is asked for, else None)."""
    from marlguard.generator.blackbox import load_for_team
    from marlguard.generator.maddpg.team import load_shipped, load_team
    from marlguard.generator.rollout.execution import check_execution

    try:
        check_execution(job.execution)
        team = load_team(job.team, env=env) if job.team else load_shipped(env)
        replica = load_for_team(team, job.blackbox, execution=job.execution) if "black" in job.settings else None
    except MarlguardError:
        raise
    except ValueError as err:
        raise UsageError(str(err)) from None
    return team, replica


def _maker(name: str, setting: str, compromised: int | None, replica):
    """A factory of fresh attack objects (calibrate makes its own), the replica attached in black-box."""
    from marlguard.generator.attacks import make_attack

    def make():
        a = make_attack(name, 0.5, setting, compromised)
        return a.use_replica(replica) if setting == "black" else a
    return make
