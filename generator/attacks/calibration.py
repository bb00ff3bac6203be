"""Shipped rate -> threshold tables of the thresholded attacks, one JSON per env x attack x setting x agent.

A table maps requested rates to the threshold b whose *closed-loop* realised rate (attacked rollouts on
the ``attack_calibration`` seeds, see ``calibrate_loop``) equals them. Off-grid rates interpolate
linearly between grid rows, with the bounds (rate 0, the highest score seen) and (max_rate, the lowest
finite score seen) at the ends; rates up to ``max_rate`` (1 except for the stealthy attack) work.
Every table records the team id and the execution mode (``rollout.execution``; a table without one is
soft) it was made for; using it on another team or under the other mode is an error. The shipped tables of
each mode are in their own folder, ``calibrations/<mode>/`` (``table_dir``): a run loads the folder of its
own execution mode. ``manifest.json`` beside the tables records each file's sha256 (and team, seeds, wall
time, command); a table is loaded only when its bytes match it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from marlguard.generator.rollout.execution import (
    ARTIFACT_DEFAULT,
    DEFAULT_EXECUTION,
    check_execution,
    check_made_for,
)
from marlguard.streams.artifacts import read_json, sha256_file, with_provenance, write_json
from marlguard.streams.errors import ArtifactError, UsageError

FORMAT = "marlguard-attack-calibration/1"
TABLES_ROOT = Path(__file__).resolve().parent / "calibrations"  # one folder per execution mode below it
MANIFEST = "manifest.json"
ABOUT = "closed-loop rate -> threshold tables of the thresholded attacks"
RECORDED = ("seed_range", "first_seed", "episodes", "wall_s", "command")  # from a table's own manifest into its entry
RATE_GRID = tuple(round(0.05 * k, 2) for k in range(1, 20))  # 0.05 .. 0.95
REACH_SLACK = 0.02  # a rate this close above max_rate still counts as reachable (fires everywhere it can)


def table_dir(execution: str = DEFAULT_EXECUTION) -> Path:
    """The folder of the shipped tables made for ``execution``: ``calibrations/<mode>/``."""
    return TABLES_ROOT / check_execution(execution)


def table_path(env: str, attack: str, setting: str, compromised: int, root: Path) -> Path:
    return Path(root) / f"{env}_{attack}_{setting}_m{compromised}.json"


def regenerate_hint(env: str, attack: str, setting: str, execution: str = DEFAULT_EXECUTION) -> str:
    # --out names the folder tables are loaded from: the command writes elsewhere unless told.
    return (f"marlguard calibrate --env {env} --attack {attack} --setting {setting} --execution {execution} "
            f"--out {table_dir(execution)}")


class CalibrationLoadError(ArtifactError):
    """A calibration table that cannot be used: missing, not matching its checksum, or for another team."""


@dataclass
class CalibrationTable:
    """rates (ascending) -> thresholds (descending); ``realised`` the closed-loop rate each achieved."""

    env: str
    attack: str
    setting: str
    compromised: int
    team_id: str
    episode_len: int
    rates: list[float]
    thresholds: list[float]
    realised: list[float]
    max_rate: float
    score_max: float
    score_min: float
    manifest: dict = field(default_factory=dict)
    execution: str = ARTIFACT_DEFAULT  # the execution mode its closed loop ran under

    def threshold(self, rate: float) -> float:
        """b(rate) by linear interpolation; -inf at or above max_rate; an error beyond reach."""
        if rate > self.max_rate + REACH_SLACK:
            raise UsageError(f"{self.attack}/{self.setting} on {self.env} reaches at most a rate of "
                             f"{self.max_rate:.3f} on team {self.team_id[:12]}; {rate} was requested")
        if rate >= self.max_rate:
            return -np.inf
        r = [0.0] + list(self.rates) + [self.max_rate]
        b = [self.score_max] + list(self.thresholds) + [self.score_min]
        keep = [k for k in range(len(r)) if k == 0 or r[k] > r[k - 1]]  # strictly increasing for interp
        return float(np.interp(rate, [r[k] for k in keep], [b[k] for k in keep]))

    def to_json(self) -> dict:
        return {"format": FORMAT, **asdict(self)}

    def save(self, root: Path | None = None) -> Path:
        """Writes the table and its entry in ``root/manifest.json`` (sha256, team, seeds, command,
        provenance), each whole or not at all; ``root`` None: the shipped folder of its execution mode."""
        path = table_path(self.env, self.attack, self.setting, self.compromised,
                          table_dir(self.execution) if root is None else root)
        write_json(path, self.to_json(), indent=1)
        record(path, self)
        return path


def read_manifest(root: Path) -> dict:
    """``root/manifest.json`` ({"what", "tables": {file name: entry}}), empty when there is none yet."""
    man = read_json(Path(root) / MANIFEST, "attack calibration manifest", CalibrationLoadError, missing_ok=True)
    if man is None:
        return {"what": ABOUT, "tables": {}}
    if not isinstance(man, dict) or not isinstance(man.get("tables"), dict):
        raise CalibrationLoadError(f"{Path(root) / MANIFEST} is not an attack calibration manifest (no tables)")
    return man


def record(path: Path, table: CalibrationTable) -> dict:
    """Records ``path``'s sha256 and what it was made from in the manifest beside it; returns the entry."""
    man = read_manifest(path.parent)
    entry = {"sha256": sha256_file(path), "team_id": table.team_id, "env": table.env, "attack": table.attack,
             "setting": table.setting, "compromised": table.compromised, "execution": table.execution,
             **{k: table.manifest[k] for k in RECORDED if k in table.manifest}}
    man["tables"][path.name] = with_provenance(entry)
    write_json(path.parent / MANIFEST, man, indent=1, sort_keys=True)
    return man["tables"][path.name]


def read_table(path: Path, sha256: str | None = None) -> CalibrationTable:
    """A table from its JSON file (refused unless its sha256 is ``sha256``, when given); a one-line
    CalibrationLoadError naming the file for anything else."""
    d = read_json(path, "attack calibration", CalibrationLoadError, sha256=sha256)
    if not isinstance(d, dict) or d.pop("format", None) != FORMAT:
        raise CalibrationLoadError(f"{path} is not an attack calibration table ({FORMAT})")
    try:
        return CalibrationTable(**d)
    except TypeError as e:
        raise CalibrationLoadError(f"{path}: malformed attack calibration table ({e})") from None


def load_table(env: str, attack: str, setting: str, compromised: int, team_id: str,
               root: Path | None = None, execution: str = DEFAULT_EXECUTION) -> CalibrationTable:
    """The table for this attack in ``root`` (None: the shipped folder of ``execution``), checked against its
    manifest's sha256, the team it is used on and the run's execution mode (a table of the other mode is
    refused by what it records, wherever it lies)."""
    root = table_dir(execution) if root is None else Path(root)
    path = table_path(env, attack, setting, compromised, root)
    hint = regenerate_hint(env, attack, setting, execution)
    if not path.is_file():
        raise CalibrationLoadError(f"no {attack}/{setting} calibration for {env} agent {compromised} ({path.name}); "
                                   f"make it with: {hint}")
    entry = read_manifest(root)["tables"].get(path.name)
    if not isinstance(entry, dict) or "sha256" not in entry:
        raise CalibrationLoadError(f"{path}: no sha256 recorded for it in {Path(root) / MANIFEST}; "
                                   f"make it with: {hint}")
    table = read_table(path, entry["sha256"])
    if team_id and table.team_id != team_id:
        raise CalibrationLoadError(f"{path.name} was calibrated for team {table.team_id[:12]}, not {team_id[:12]}; "
                                   f"recalibrate with: {hint} --team PATH")
    check_made_for(table.execution, execution, path, CalibrationLoadError)
    return table
